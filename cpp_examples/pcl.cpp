// pcl: a pcl::PointCloud<pcl::PointXYZI> (from a KITTI .bin or a .pcd) handed to the library in
// place: the cloud's point array is read with its own stride and field offsets, no copy.
//   pcl_example (SCAN.bin | CLOUD.pcd) OUT_DIR [exact|polar]
// Writes OUT_DIR/layers.npy (float32 (5, 501, 1001)).
#include "common.hpp"

#include <pcl/io/pcd_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <iostream>

int main(int argc, char **argv) {
  const char *usage = "usage: pcl_example (SCAN.bin | CLOUD.pcd) OUT_DIR [exact|polar]\n";
  if (argc < 3) {
    std::cerr << usage;
    return 2;
  }
  try {
    const std::string in = argv[1], out = argv[2];
    example::Args args(argc, argv, 3);
    const bool polar = args.polar();
    args.finish();
    pcl::PointCloud<pcl::PointXYZI> cloud;
    if (in.size() > 4 && in.compare(in.size() - 4, 4, ".pcd") == 0) {
      if (pcl::io::loadPCDFile(in, cloud) != 0) throw std::runtime_error(in + ": cannot read the PCD file");
    } else {
      const std::vector<float> v = example::read_kitti(in);
      cloud.resize(v.size() / 4);
      for (size_t i = 0; i < cloud.size(); ++i) {
        cloud[i].x = v[4 * i];
        cloud[i].y = v[4 * i + 1];
        cloud[i].z = v[4 * i + 2];
        cloud[i].intensity = v[4 * i + 3];
      }
    }
    // Stride and offsets from the type itself (offsetof is not allowed on PCL's aligned unions).
    const pcl::PointXYZI probe;
    const auto *base = reinterpret_cast<const uint8_t *>(&probe);
    const auto off = [&](const float *field) { return static_cast<size_t>(reinterpret_cast<const uint8_t *>(field) - base); };

    gridcore_mapper *mapper = nullptr;
    example::check(gridcore_mapper_new(polar ? GRIDCORE_MODE_POLAR : GRIDCORE_MODE_EXACT, 0.0f, &mapper), "mapper_new");
    gridcore_stats stats{};
    example::check(gridcore_mapper_compute(mapper, reinterpret_cast<const uint8_t *>(cloud.points.data()), cloud.size(),
                                           sizeof(pcl::PointXYZI), off(&probe.x), off(&probe.y), off(&probe.z),
                                           off(&probe.intensity), &stats),
                   "compute");
    std::cout << in << ": " << stats.points << " points (pcl::PointXYZI, stride " << sizeof(pcl::PointXYZI)
              << ", intensity at byte " << off(&probe.intensity) << "), " << stats.used << " used\n";
    std::vector<float> layers(GRIDCORE_LAYERS * GRIDCORE_CELLS);
    size_t n = 0;
    example::check(gridcore_mapper_layers(mapper, layers.data(), layers.size(), &n), "layers");
    example::write_npy(out + "/layers.npy", layers, GRIDCORE_LAYERS);
    gridcore_mapper_free(mapper);
    return 0;
  } catch (const example::UsageError &e) {
    std::cerr << "pcl_example: " << e.what() << "\n" << usage;
    return 2;
  } catch (const std::exception &e) {
    std::cerr << "pcl_example: error: " << e.what() << "\n";
    return 1;
  }
}
