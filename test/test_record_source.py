"""The loop's own record at the source: StepRecord blocks into the recorder's bag."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np

from fjr_bag.bag_read import raw_messages
from fjr_bag.bag_write import loop_topics
from fjr_controller.law import OUTPUT_FIELDS
from fjr_hardware.interface import JointSample
from fjr_msgs_py.contract import JOINT_STATES, command_topic
from fjr_msgs_py.loop_record import StepRecord
from fjr_sim.fastsim import loop_block, run_lockstep
from fjr_sim.scenario import load_scenario
from fjr_sim.simulate import loop_settings, run_info, simulate, steps_for

DURATION = 0.2


def test_a_step_record_gives_the_blocks_of_the_arrays():
    """Rows added one step at a time are the compiled loop's arrays, bit for bit."""
    sc = load_scenario('sim1')
    arrays = run_lockstep(sc, 30)
    _, every = loop_settings(sc)
    n = len(sc.joint_names)
    record = StepRecord(n, block_steps=7)
    blocks = []
    for k in range(arrays.x.shape[0]):
        x = arrays.x[k]
        sample = JointSample(
            int(arrays.stamps_ns[k]),
            *(x[i * n : (i + 1) * n] for i in range(5)),
            arrays.joint_torque[k],
        )
        law = [SimpleNamespace(**dict(zip(OUTPUT_FIELDS, arrays.law[k, j]))) for j in range(n)]
        record.add(
            k,
            sample,
            arrays.law[k, :, 0],
            [True] * n,
            [law[j] if k % every[j] == 0 else None for j in range(n)],
        )
        if record.full:
            blocks.append(record.take())
    blocks.append(record.take())
    assert record.take() is None and [len(b) for b in blocks] == [7, 7, 7, 7, 3]
    whole = loop_block(arrays, 0, arrays.x.shape[0], every)
    for name in ('stamps_ns', 'x', 'joint_torque', 'v', 'commanded', 'stated'):
        np.testing.assert_array_equal(
            np.concatenate([getattr(b, name) for b in blocks]), getattr(whole, name), err_msg=name
        )
    rows = whole.stated
    np.testing.assert_array_equal(
        np.concatenate([b.state for b in blocks])[rows], whole.state[rows]
    )


def test_the_recorder_writes_the_loops_blocks_as_the_offline_simulator(tmp_path, rclpy_context):
    """record_at_source: no subscription on the loop's topics; the blocks handed to it are
    the offline simulator's messages byte for byte (/tf with them), and the recorder stops
    at its stop stamp once the last block is in."""
    from rclpy.parameter import Parameter

    from fjr_record.recorder import Recorder

    sc = load_scenario('sim1')
    n_steps = steps_for(DURATION, sc.control_period)
    info = tmp_path / 'run_info.json'
    info.write_text(json.dumps(run_info(sc, 'lockstep', DURATION)))
    stop = n_steps * 1_000_000
    rec = Recorder(
        context=rclpy_context,
        parameter_overrides=[
            Parameter('bag_path', value=str(tmp_path / 'bag')),
            Parameter('joint_names', value=list(sc.joint_names)),
            Parameter('run_info_file', value=str(info)),
            Parameter('stop_after_stamp_ns', value=stop),
        ],
    )
    try:
        assert rec.count_subscribers(JOINT_STATES) == 1
        sink = rec.record_at_source()
        assert rec.count_subscribers(JOINT_STATES) == 0
        assert rec.count_subscribers(command_topic('joint1')) == 0
        arrays = run_lockstep(sc, n_steps)
        _, every = loop_settings(sc)
        sink(loop_block(arrays, 0, 120, every))
        assert not rec.recording.finished
        sink(loop_block(arrays, 120, n_steps + 1, every))
        assert rec.recording.finished
        rec.recording.close()
    finally:
        rec.destroy_node()
    ours = raw_messages(tmp_path / 'bag')
    theirs = raw_messages(simulate(sc, tmp_path / 'offline', DURATION).bag)
    for topic in loop_topics(sc.joint_names):
        assert ours[topic] == theirs[topic], topic
