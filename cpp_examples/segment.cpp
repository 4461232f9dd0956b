// segment: a KITTI .bin scan -> layers -> the model's semantic grid, through the C ABI (a
// gridcore package built with GRIDCORE_FEATURES=infer).
//   segment MODEL.onnx SCAN.bin OUT_DIR [exact|polar] [--probabilities]
// Writes OUT_DIR/classes.npy (uint8 (501, 1001), class ids 0-11, as `semgrid predict` writes
// them) and, with --probabilities, OUT_DIR/probabilities.npy (float32 (12, 501, 1001)); prints
// the provider and the cells per class.
#include "common.hpp"

#include <iostream>

namespace {

// Throws with the status message and, for a segmenter error, the library's detail.
void check_seg(gridcore_status s, const char *what) {
  if (s == GRIDCORE_STATUS_OK) return;
  char detail[1024];
  size_t n = 0;
  gridcore_last_error_message(detail, sizeof detail, &n);
  try {
    example::check(s, what);
  } catch (const std::runtime_error &e) {
    throw std::runtime_error(std::string(e.what()) + (n ? std::string(": ") + detail : std::string()));
  }
}

const char *const kClassNames[12] = {"vehicle",      "person",   "two-wheel", "rider",      "road",  "sidewalk",
                                     "other-ground", "building", "object",    "vegetation", "trunk", "terrain"};

}  // namespace

int main(int argc, char **argv) {
  const char *usage = "usage: segment MODEL.onnx SCAN.bin OUT_DIR [exact|polar] [--probabilities]\n";
  if (argc < 4) {
    std::cerr << usage;
    return 2;
  }
  try {
    const std::string model = argv[1], scan = argv[2], out = argv[3];
    example::Args args(argc, argv, 4);
    const bool polar = args.polar();
    const bool probabilities = args.flag("--probabilities");
    args.finish();
    const std::vector<float> pts = example::read_kitti(scan);
    gridcore_mapper *mapper = nullptr;
    example::check(gridcore_mapper_new(polar ? GRIDCORE_MODE_POLAR : GRIDCORE_MODE_EXACT, 0.0f, &mapper), "mapper_new");
    const auto *bytes = reinterpret_cast<const uint8_t *>(pts.data());
    example::check(gridcore_mapper_compute(mapper, bytes, pts.size() / 4, 16, 0, 4, 8, 12, nullptr), "compute");

    // CPU, two ONNX Runtime threads; GRIDCORE_PROVIDER_AUTO would take a GPU where there is one.
    gridcore_segmenter *seg = nullptr;
    check_seg(gridcore_segmenter_new(model.c_str(), GRIDCORE_PROVIDER_CPU, 0, 2, 0, nullptr, &seg), "segmenter_new");
    uint32_t provider = 0;
    check_seg(gridcore_segmenter_provider(seg, &provider), "segmenter_provider");

    std::vector<uint8_t> classes(GRIDCORE_CELLS);
    std::vector<float> probs(probabilities ? 12 * GRIDCORE_CELLS : 0);
    // The mapper's layers are read in place: no copy of its 10 MB.
    check_seg(gridcore_segmenter_segment(seg, mapper, classes.data(), classes.size(),
                                         probabilities ? probs.data() : nullptr, probs.size()),
              "segment");
    example::write_npy_u8(out + "/classes.npy", classes);
    if (probabilities) example::write_npy_raw(out + "/probabilities.npy", probs.data(), probs.size(), 4, "<f4", 12);

    size_t per_class[12] = {};
    for (uint8_t c : classes) per_class[c < 12 ? c : 0] += 1;
    std::cout << model << " on " << scan << " (provider " << (provider == GRIDCORE_PROVIDER_CPU ? "cpu" : "gpu")
              << "):";
    for (int c = 0; c < 12; ++c)
      if (per_class[c]) std::cout << ' ' << kClassNames[c] << '=' << per_class[c];
    std::cout << '\n';
    gridcore_segmenter_free(seg);
    gridcore_mapper_free(mapper);
    return 0;
  } catch (const example::UsageError &e) {
    std::cerr << "segment: " << e.what() << "\n" << usage;
    return 2;
  } catch (const std::exception &e) {
    std::cerr << "segment: error: " << e.what() << "\n";
    return 1;
  }
}
