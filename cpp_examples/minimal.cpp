// minimal: a KITTI .bin scan -> the five layers through the C ABI.
//   minimal SCAN.bin OUT_DIR [exact|polar] [--bench N] [--threads T]
// Writes OUT_DIR/layers.npy (float32 (5, 501, 1001), as `semgrid layers`) and one PGM per
// layer, and prints the stats. With --bench N, times N computations of the warm mapper and
// prints a line in the format of `semgrid bench layers`. With --threads T (2-16) every scan
// is computed in T parts on T threads (gridcore_mapper_compute_parallel): the same layers.
#include "common.hpp"

#include <iostream>

int main(int argc, char **argv) {
  const char *usage = "usage: minimal SCAN.bin OUT_DIR [exact|polar] [--bench N] [--threads T]\n";
  if (argc < 3) {
    std::cerr << usage;
    return 2;
  }
  try {
    const std::string scan = argv[1], out = argv[2];
    example::Args args(argc, argv, 3);
    const bool polar = args.polar();
    const int reps = static_cast<int>(args.option("--bench", 0, 1, 1000000));
    const auto threads = static_cast<uint32_t>(args.option("--threads", 1, 1, 16));
    args.finish();
    // One scan's layers, on one thread or split over `threads`.
    auto compute = [&](gridcore_mapper *m, const uint8_t *b, size_t n, gridcore_stats *st) {
      return threads > 1 ? gridcore_mapper_compute_parallel(m, b, n, 16, 0, 4, 8, 12, threads, st)
                         : gridcore_mapper_compute(m, b, n, 16, 0, 4, 8, 12, st);
    };

    const std::vector<float> pts = example::read_kitti(scan);
    const size_t count = pts.size() / 4;
    gridcore_mapper *mapper = nullptr;
    example::check(gridcore_mapper_new(polar ? GRIDCORE_MODE_POLAR : GRIDCORE_MODE_EXACT, 0.0f, &mapper), "mapper_new");

    gridcore_stats stats{};
    const auto *bytes = reinterpret_cast<const uint8_t *>(pts.data());
    example::check(compute(mapper, bytes, count, &stats), "compute");
    std::cout << scan << ": " << stats.points << " points, " << stats.used << " used, " << stats.outside_grid
              << " outside the grid, " << stats.skipped_non_finite << " skipped (not finite)\n";

    std::vector<float> layers(GRIDCORE_LAYERS * GRIDCORE_CELLS);
    size_t n = 0;
    example::check(gridcore_mapper_layers(mapper, layers.data(), layers.size(), &n), "layers");
    example::write_npy(out + "/layers.npy", layers, GRIDCORE_LAYERS);
    const float ranges[GRIDCORE_LAYERS][2] = {{0, 1}, {-2.5f, 2.5f}, {-2.5f, 2.5f}, {0, 1000}, {-2.5f, 2.5f}};
    for (uint32_t l = 0; l < GRIDCORE_LAYERS; ++l) {
      const float *view = nullptr;
      size_t len = 0;
      example::check(gridcore_mapper_layer_view(mapper, l, &view, &len), "layer_view");
      example::write_pgm(out + "/" + example::kLayerNames[l] + ".pgm", view, ranges[l][0], ranges[l][1]);
    }

    example::bench_layers(reps, polar ? "polar" : "exact", count,
                          [&] { example::check(compute(mapper, bytes, count, nullptr), "compute"); });
    gridcore_mapper_free(mapper);
    return 0;
  } catch (const example::UsageError &e) {
    std::cerr << "minimal: " << e.what() << "\n" << usage;
    return 2;
  } catch (const std::exception &e) {
    std::cerr << "minimal: error: " << e.what() << "\n";
    return 1;
  }
}
