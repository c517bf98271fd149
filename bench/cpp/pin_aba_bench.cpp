// Pinocchio ABA timing in C++ (no Python call overhead), for `python -m bench` (dynamics).
// stdin: n gravity N, then n lines "d a alpha m cx cy cz ixx iyy izz" (standard DH, CoM and
// principal inertia in frame i). Builds the same model as bench/pin_model.py, then times
// pinocchio::aba over N pre-generated random states (best of 5 repeats).
// stdout: one JSON line {"aba_ns": ..., "rnea_ns": ..., "checksum": ...}.
#include <chrono>
#include <cstdio>
#include <string>
#include <iostream>
#include <random>
#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

int main() {
  int n, N;
  double g;
  std::cin >> n >> g >> N;
  pinocchio::Model model;
  pinocchio::Model::JointIndex parent = 0;
  pinocchio::SE3 placement = pinocchio::SE3::Identity();
  for (int i = 0; i < n; ++i) {
    double d, a, al, m, cx, cy, cz, ixx, iyy, izz;
    std::cin >> d >> a >> al >> m >> cx >> cy >> cz >> ixx >> iyy >> izz;
    auto jid = model.addJoint(parent, pinocchio::JointModelRZ(), placement,
                              "joint" + std::to_string(i + 1));
    Eigen::Matrix3d R;
    R << 1, 0, 0, 0, std::cos(al), -std::sin(al), 0, std::sin(al), std::cos(al);
    pinocchio::SE3 Mi(R, Eigen::Vector3d(a, 0, d));
    Eigen::Matrix3d I = Eigen::Vector3d(ixx, iyy, izz).asDiagonal();
    pinocchio::Inertia Y(m, Eigen::Vector3d(cx, cy, cz), I);
    model.appendBodyToJoint(jid, Mi.act(Y), pinocchio::SE3::Identity());
    parent = jid;
    placement = Mi;
  }
  model.gravity.linear(Eigen::Vector3d(0, 0, -g));
  pinocchio::Data data(model);
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> uq(-3.14159, 3.14159), uv(-3, 3), ut(-50, 50);
  std::vector<Eigen::VectorXd> Q(N), V(N), T(N);
  for (int k = 0; k < N; ++k) {
    Q[k].resize(n); V[k].resize(n); T[k].resize(n);
    for (int i = 0; i < n; ++i) { Q[k][i] = uq(rng); V[k][i] = uv(rng); T[k][i] = ut(rng); }
  }
  double checksum = 0, best_aba = 1e300, best_rnea = 1e300;
  for (int rep = 0; rep < 5; ++rep) {
    auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < N; ++k) {
      pinocchio::aba(model, data, Q[k], V[k], T[k]);
      checksum += data.ddq[0];
    }
    auto t1 = std::chrono::steady_clock::now();
    for (int k = 0; k < N; ++k) {
      pinocchio::rnea(model, data, Q[k], V[k], T[k]);
      checksum += data.tau[0];
    }
    auto t2 = std::chrono::steady_clock::now();
    best_aba = std::min(best_aba, std::chrono::duration<double, std::nano>(t1 - t0).count() / N);
    best_rnea = std::min(best_rnea, std::chrono::duration<double, std::nano>(t2 - t1).count() / N);
  }
  // Echo the first state and its ddq so the caller can check this C++ model against fjr.
  pinocchio::aba(model, data, Q[0], V[0], T[0]);
  auto vec = [](const Eigen::VectorXd &x) {
    std::string s = "[";
    char buf[40];
    for (int i = 0; i < x.size(); ++i) {
      std::snprintf(buf, sizeof buf, "%s%.17g", i ? ", " : "", x[i]);
      s += buf;
    }
    return s + "]";
  };
  std::printf("{\"aba_ns\": %.3f, \"rnea_ns\": %.3f, \"checksum\": %.17g, \"q\": %s, "
              "\"v\": %s, \"tau\": %s, \"ddq\": %s}\n", best_aba, best_rnea, checksum,
              vec(Q[0]).c_str(), vec(V[0]).c_str(), vec(T[0]).c_str(), vec(data.ddq).c_str());
  return 0;
}
