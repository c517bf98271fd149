# Sim 1 on realistic sensors, with the voltage law's hardware settings (docs/hardware_law.md).
# A layer over config/scenarios/sim1.yaml (everything not set here is Sim 1's): encoders of
# 16 384 counts per revolution on θ and θm, angle noise σ = 1e-4 rad, velocities by backward
# differences; the law keeps the paper's gains and adds
# - the joint observer (hw.observer_*): θ, θ̇ estimated from the measured joint and rotor
#   angles with the spring model θ̈ = K̂/M̂ (r̂ θm − θ) + b̂, bandwidth 5 rad/s. K̂/M̂ is the
#   joint stiffness over the geometric mean of the smallest and the largest link inertia the
#   joint moves in Sim 1's workspace, √(min D_ii · max D_ii) (docs/hardware_law.md: K over the
#   smallest inertia chatters from 2 ms of latency on joint 1; far below the range is unstable);
# - a first-order low-pass of τ = 10 ms on θmd, whose exact derivative replaces the difference;
# - a low-pass of τd = 3 ms on the law's time-delay estimate v_{k-1} − k̂b θ̇m (hw.tde_filter_s):
#   robustness to latency beyond one period and to a slower motor (rotor inertia, inductance:
#   the stability map);
# - gap-aware steps (hw.gap_aware): after samples the law did not get (real time: a late loop),
#   the observer and the filter step through the missed instants, the measurements
#   interpolated linearly; with every sample there (lockstep) nothing changes.
# - the voltage the motor received (hw.received_voltage: held): once the loop stalled (no command
#   took effect for 2.5 periods: the hardware's record says so), v_{k-1} in the law is the voltage
#   in force, not the command the motor never got; otherwise, and whenever the hardware keeps no
#   record (lockstep, a driver process), v_{k-1} as before, bit for bit.
# hw.latency_s stays 0: measured harmful, the θmd filter handles latency (docs/hardware_law.md).
fjr_scenario:
  ros__parameters:
    base: sim1
plant:
  ros__parameters:
    sensor:
      encoder_counts_per_rev: 16384
      noise_rad: 1.0e-4
      velocity: difference
      seed: 0
joint1_controller:
  ros__parameters:
    hw:
      observer_bandwidth_rad_per_s: 5.0
      # K / sqrt(min D_11 max D_11) = 500 N m/rad / sqrt(0.0666 * 2.2175) kg m^2
      observer_spring_rate_per_s2: 1301.0
      observer_gear_ratio: 0.01
      md_filter_s: 0.01
      md_filter_order: 1
      gap_aware: true
      tde_filter_s: 0.003
      received_voltage: held
joint2_controller:
  ros__parameters:
    hw:
      observer_bandwidth_rad_per_s: 5.0
      # K / sqrt(min D_22 max D_22) = 500 / sqrt(1.1054 * 2.1675)
      observer_spring_rate_per_s2: 323.0
      observer_gear_ratio: 0.01
      md_filter_s: 0.01
      md_filter_order: 1
      gap_aware: true
      tde_filter_s: 0.003
      received_voltage: held
joint3_controller:
  ros__parameters:
    hw:
      observer_bandwidth_rad_per_s: 5.0
      # K / D_33 = 500 / 0.25 (constant)
      observer_spring_rate_per_s2: 2000.0
      observer_gear_ratio: 0.01
      md_filter_s: 0.01
      md_filter_order: 1
      gap_aware: true
      tde_filter_s: 0.003
      received_voltage: held
