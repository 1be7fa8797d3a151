// One WBC tick's worth of model work in Pinocchio (C++), the reference for
// models/benches/model_tick.rs. Built and run by tools/bench_pin.py against the `pin` wheel.
// Usage: pin_tick_bench URDF Q_CSV V_CSV FRAME [FRAME ...]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/parsers/urdf.hpp>

static Eigen::VectorXd parse(const std::string& csv) {
  std::vector<double> xs;
  std::stringstream ss(csv);
  std::string item;
  while (std::getline(ss, item, ',')) xs.push_back(std::stod(item));
  return Eigen::Map<Eigen::VectorXd>(xs.data(), xs.size());
}

template <typename F>
static double median_us(F&& work, int batches = 31, int iters = 20000) {
  std::vector<double> t;
  for (int b = 0; b < batches; ++b) {
    auto start = std::chrono::steady_clock::now();
    for (int i = 0; i < iters; ++i) work();
    auto end = std::chrono::steady_clock::now();
    t.push_back(std::chrono::duration<double, std::micro>(end - start).count() / iters);
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

int main(int argc, char** argv) {
  if (argc < 5) {
    std::fprintf(stderr, "usage: %s URDF Q_CSV V_CSV FRAME...\n", argv[0]);
    return 2;
  }
  pinocchio::Model model;
  pinocchio::urdf::buildModel(argv[1], pinocchio::JointModelFreeFlyer(), model);
  pinocchio::Data data(model);
  const Eigen::VectorXd q = parse(argv[2]);
  const Eigen::VectorXd v = parse(argv[3]);
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(model.nv);
  std::vector<pinocchio::FrameIndex> frames;
  for (int i = 4; i < argc; ++i) frames.push_back(model.getFrameId(argv[i], pinocchio::BODY));
  pinocchio::Data::Matrix6x J(6, model.nv);
  double sink = 0.0;
  const auto LWA = pinocchio::LOCAL_WORLD_ALIGNED;

  auto tick = [&]() {
    pinocchio::forwardKinematics(model, data, q, v, zero);
    pinocchio::updateFramePlacements(model, data);
    pinocchio::computeJointJacobians(model, data, q);
    pinocchio::crba(model, data, q);
    pinocchio::nonLinearEffects(model, data, q, v);
    for (auto f : frames) {
      J.setZero();
      pinocchio::getFrameJacobian(model, data, f, LWA, J);
      sink += pinocchio::getFrameClassicalAcceleration(model, data, f, LWA).linear()[2] + J(0, 0);
    }
  };
  auto all_terms = [&]() {
    pinocchio::computeAllTerms(model, data, q, v);
    pinocchio::updateFramePlacements(model, data);
    for (auto f : frames) {
      J.setZero();
      pinocchio::getFrameJacobian(model, data, f, LWA, J);
      sink += pinocchio::getFrameClassicalAcceleration(model, data, f, LWA).linear()[2] + J(0, 0);
    }
  };
  auto fk = [&]() {
    pinocchio::forwardKinematics(model, data, q);
    pinocchio::updateFramePlacements(model, data);
    sink += data.oMf[1].translation()[0];
  };
  auto crba = [&]() { sink += pinocchio::crba(model, data, q)(0, 0); };
  auto rnea = [&]() { sink += pinocchio::rnea(model, data, q, v, v)[0]; };
  auto nle = [&]() { sink += pinocchio::nonLinearEffects(model, data, q, v)[0]; };

  std::printf("tick %.3f\n", median_us(tick));
  std::printf("tick_all_terms %.3f\n", median_us(all_terms));
  std::printf("forward_kinematics_frames %.3f\n", median_us(fk));
  std::printf("crba %.3f\n", median_us(crba));
  std::printf("rnea %.3f\n", median_us(rnea));
  std::printf("nonlinear_effects %.3f\n", median_us(nle));
  std::fprintf(stderr, "checksum %g\n", sink);
  return 0;
}
