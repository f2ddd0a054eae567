// One-core C++ timing loop of Pinocchio's aba and crba, header-only (no Pinocchio library linked).
//
//   g++ -O3 -march=native -DNDEBUG -std=c++17 -I<pin wheel>/cmeel.prefix/include
//       -I/usr/include/eigen3 pinocchio_loop.cpp -o pinocchio_loop
//   ./pinocchio_loop model.txt N
//
// model.txt is written by benchmarks/robots.py from pin.buildModelFromUrdf: one line per
// joint "parent type ax ay az R00..R22 px py pz mass cx cy cz Ixx Ixy Iyy Ixz Iyz Izz"
// (the joint types, placements and inertias of the Python model, so both loops run the same
// model; a free-flyer root too). Prints the mean nanoseconds per aba and per crba call over N random states.
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody.hpp>

#include <chrono>
#include <fstream>
#include <iostream>
#include <random>
#include <string>
#include <vector>

using namespace pinocchio;

static JointModel make_joint(const std::string& t, const Eigen::Vector3d& a) {
  if (t == "JointModelRX") return JointModelRX();
  if (t == "JointModelRY") return JointModelRY();
  if (t == "JointModelRZ") return JointModelRZ();
  if (t == "JointModelPX") return JointModelPX();
  if (t == "JointModelPY") return JointModelPY();
  if (t == "JointModelPZ") return JointModelPZ();
  if (t == "JointModelRevoluteUnaligned") return JointModelRevoluteUnaligned(a);
  if (t == "JointModelPrismaticUnaligned") return JointModelPrismaticUnaligned(a);
  if (t == "JointModelFreeFlyer") return JointModelFreeFlyer();
  throw std::runtime_error("unsupported joint type " + t);
}

int main(int argc, char** argv) {
  if (argc < 3) { std::cerr << "usage: pinocchio_loop model.txt N\n"; return 2; }
  std::ifstream in(argv[1]);
  const long N = std::stol(argv[2]);
  Model model;
  int parent; std::string type;
  while (in >> parent >> type) {
    Eigen::Vector3d a, p, c; Eigen::Matrix3d R; double m, xx, xy, yy, xz, yz, zz;
    in >> a[0] >> a[1] >> a[2];
    for (int i = 0; i < 3; ++i) for (int j = 0; j < 3; ++j) in >> R(i, j);
    in >> p[0] >> p[1] >> p[2] >> m >> c[0] >> c[1] >> c[2] >> xx >> xy >> yy >> xz >> yz >> zz;
    const JointIndex id = model.addJoint(parent, make_joint(type, a), SE3(R, p),
                                         "j" + std::to_string(model.njoints));
    Symmetric3 I(xx, xy, yy, xz, yz, zz);
    model.appendBodyToJoint(id, Inertia(m, c, I), SE3::Identity());
  }
  Data data(model);
  std::mt19937 rng(0);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  const long K = 1000;  // distinct states, cycled (they stay in cache, as a batch would not)
  std::vector<Eigen::VectorXd> q(K), v(K), tau(K);
  for (long k = 0; k < K; ++k) {
    q[k] = Eigen::VectorXd(model.nq); v[k] = Eigen::VectorXd(model.nv); tau[k] = Eigen::VectorXd(model.nv);
    for (int i = 0; i < model.nq; ++i) q[k][i] = U(rng);
    for (int i = 0; i < model.nv; ++i) { v[k][i] = U(rng); tau[k][i] = U(rng); }
    normalize(model, q[k]);  // unit quaternions for a free-flyer root
  }
  double sink = 0;
  auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < N; ++i) { aba(model, data, q[i % K], v[i % K], tau[i % K]); sink += data.ddq[0]; }
  auto t1 = std::chrono::steady_clock::now();
  for (long i = 0; i < N; ++i) { crba(model, data, q[i % K]); sink += data.M(0, 0); }
  auto t2 = std::chrono::steady_clock::now();
  const double aba_ns = std::chrono::duration<double, std::nano>(t1 - t0).count() / N;
  const double crba_ns = std::chrono::duration<double, std::nano>(t2 - t1).count() / N;
  std::cout << "aba_ns " << aba_ns << " crba_ns " << crba_ns << " sink " << sink << "\n";
  return 0;
}
