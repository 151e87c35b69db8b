// PCL's side of `benches/peers/run.sh`: times pcl::VoxelGrid (leaf 5 mm), point-to-point
// pcl::IterativeClosestPoint (30 iterations, max correspondence 50 mm, identity guess) and
// pcl::SACSegmentation's RANSAC plane (threshold 5 mm, at most 1000 iterations) in-process, one
// thread (no OMP variants; RANSAC's own threads stay at -1, off), on the clouds peers.py writes.
//
//   pcl_peers TARGET.f32 SOURCE.f32
//
// Each file is raw little-endian float32 x y z triples (numpy's `astype('<f4').tofile`), no
// header: no PCL I/O, and reading is not timed. Each stage runs once to warm up, then 15 (voxel),
// 5 (ICP) or 9 (plane) times; the median goes to stdout as `peer STAGE/pcl MS` (peers.py's
// format), plus plane_adaptive (PCL's adaptive stop, see below). What each stage computed
// goes to stderr: `check ...` lines (peers.py compares them with Open3D and the true motion) and
// the iteration counts.
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/icp.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/sample_consensus/sac.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <functional>
#include <vector>

using P = pcl::PointXYZ;
using Cloud = pcl::PointCloud<P>;

namespace {

// Read-only access to the protected iteration counters, through pointers to members formed in a
// derived class's scope (well defined; the derived classes are never instantiated).
struct IcpPeek : pcl::IterativeClosestPoint<P, P> {
  static constexpr auto iterations = &IcpPeek::nr_iterations_;
};
struct SegPeek : pcl::SACSegmentation<P> {
  static constexpr auto sac = &SegPeek::sac_;
};
struct SacPeek : pcl::SampleConsensus<P> {
  static constexpr auto iterations = &SacPeek::iterations_;
};

Cloud::Ptr read_f32(const char* path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return nullptr;
  const auto size = static_cast<std::size_t>(in.tellg());
  if (size == 0 || size % 12 != 0) return nullptr;
  std::vector<float> xyz(size / 4);
  in.seekg(0);
  if (!in.read(reinterpret_cast<char*>(xyz.data()), static_cast<std::streamsize>(size)))
    return nullptr;
  auto c = pcl::make_shared<Cloud>();
  c->resize(xyz.size() / 3);
  for (std::size_t i = 0; i < c->size(); ++i)
    (*c)[i] = P(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
  return c;
}

double median_ms(const std::function<void()>& fn, int runs) {
  fn();  // warm-up
  std::vector<double> ts;
  for (int i = 0; i < runs; ++i) {
    const auto t = std::chrono::steady_clock::now();
    fn();
    ts.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t)
                     .count());
  }
  std::sort(ts.begin(), ts.end());
  return runs % 2 ? ts[runs / 2] : 0.5 * (ts[runs / 2 - 1] + ts[runs / 2]);
}

void report(const char* stage, double ms) {
  std::printf("peer %s/pcl %.4f\n", stage, ms);
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s TARGET.f32 SOURCE.f32\n", argv[0]);
    return 2;
  }
  const Cloud::Ptr target = read_f32(argv[1]), source = read_f32(argv[2]);
  if (!target || !source) {
    std::fprintf(stderr, "pcl_peers: cannot read %s or %s (raw float32 xyz)\n", argv[1], argv[2]);
    return 1;
  }
  std::fprintf(stderr, "check pcl version %s points %zu %zu\n", PCL_VERSION_PRETTY,
               target->size(), source->size());

  // Voxel grid: one centroid per occupied 5 mm voxel.
  {
    Cloud out;
    auto run = [&] {
      pcl::VoxelGrid<P> vg;
      vg.setInputCloud(target);
      vg.setLeafSize(5.0f, 5.0f, 5.0f);
      vg.filter(out);
    };
    report("voxelize", median_ms(run, 15));
    std::fprintf(stderr, "check voxelize points %zu\n", out.size());
  }

  // ICP, point to point (TransformationEstimationSVD, no rejectors, no reciprocal matches). The
  // target's kd-tree is built inside every align (a new object each run, as Open3D's
  // registration_icp builds its tree per call). Only the iteration cap may stop it: both epsilons 0
  // (translation^2 <= 0 and cos(angle) >= 1, i.e. an exactly zero update), relative MSE 0 and the
  // criteria's absolute-MSE threshold 0 (default 1e-12: would stop once the MSE stops changing).
  {
    Cloud out;
    Eigen::Matrix4f T = Eigen::Matrix4f::Identity();
    int iterations = -1, state = -1;
    auto run = [&] {
      pcl::IterativeClosestPoint<P, P> icp;
      icp.setInputSource(source);
      icp.setInputTarget(target);
      icp.setMaximumIterations(30);
      icp.setMaxCorrespondenceDistance(50.0);
      icp.setTransformationEpsilon(0.0);
      icp.setTransformationRotationEpsilon(0.0);
      icp.setEuclideanFitnessEpsilon(0.0);
      icp.getConvergeCriteria()->setAbsoluteMSE(0.0);
      icp.align(out);  // identity guess
      T = icp.getFinalTransformation();
      iterations = icp.*IcpPeek::iterations;
      state = static_cast<int>(icp.getConvergeCriteria()->getConvergenceState());
    };
    report("icp", median_ms(run, 5));
    std::fprintf(stderr,
                 "check icp iterations %d convergence_state %d (1 = iteration cap)\n"
                 "check icp_T %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n",
                 iterations, state, T(0, 0), T(0, 1), T(0, 2), T(0, 3), T(1, 0), T(1, 1), T(1, 2),
                 T(1, 3), T(2, 0), T(2, 1), T(2, 2), T(2, 3));
  }

  // RANSAC plane, SACMODEL_PLANE / SAC_RANSAC, with PCL's fixed seed (12345: every run samples
  // the same), its least-squares refit on the inliers (setOptimizeCoefficients, on by default) and
  // the inliers of the refit plane. `plane_adaptive`: setMaxIterations(1000) at PCL's default
  // probability 0.99, whose adaptive stop ends sampling once k = ln(0.01) / ln(1 - w^3) samples
  // are drawn (w: the best plane's inlier fraction so far). `plane`: probability 1 (k infinite), so exactly
  // 1000 samples as aerograsp's fixed-count plane/cpu draws (PCL stops after the sample that
  // makes the count exceed setMaxIterations, hence 999; degenerate samples are redrawn uncounted).
  auto plane = [&](const char* stage, double probability, int max_iterations) {
    pcl::PointIndices inliers;
    pcl::ModelCoefficients coef;
    int iterations = -1;
    auto run = [&] {
      pcl::SACSegmentation<P> seg;
      seg.setModelType(pcl::SACMODEL_PLANE);
      seg.setMethodType(pcl::SAC_RANSAC);
      seg.setDistanceThreshold(5.0);
      seg.setMaxIterations(max_iterations);
      seg.setProbability(probability);
      seg.setInputCloud(target);
      seg.segment(inliers, coef);
      iterations = (*(seg.*SegPeek::sac)).*SacPeek::iterations;
    };
    report(stage, median_ms(run, 9));
    std::fprintf(stderr,
                 "check %s inliers %zu samples %d (setMaxIterations %d, probability %g) plane",
                 stage, inliers.indices.size(), iterations, max_iterations, probability);
    for (float v : coef.values) std::fprintf(stderr, " %.6g", v);
    std::fprintf(stderr, "\n");
  };
  plane("plane_adaptive", 0.99, 1000);
  plane("plane", 1.0, 999);
  return 0;
}
