// bad_input: every kind of bad input through the ABI returns its status code; run under
// AddressSanitizer + UBSan by the tests, which must see no error.
//   bad_input [MODELS_DIR]
// A package with the segmenter (GRIDCORE_INFER) checks it too, with the models of MODELS_DIR
// (the project's models/: the fixture model and contract/, the files that break the contract).
#include "common.hpp"

#include <cstring>
#include <iostream>
#include <limits>

static int passed = 0, failed = 0;

static void expect(gridcore_status got, gridcore_status want, const char *what) {
  if (got == want) {
    ++passed;
  } else {
    ++failed;
    std::cerr << "FAIL " << what << ": status " << static_cast<unsigned>(got) << ", expected " << static_cast<unsigned>(want) << "\n";
  }
}

static void expect_true(bool ok, const char *what) {
  if (ok) {
    ++passed;
  } else {
    ++failed;
    std::cerr << "FAIL " << what << "\n";
  }
}

static std::string last_error() {
#if defined(GRIDCORE_INFER)
  char buf[1024];
  size_t n = 0;
  gridcore_last_error_message(buf, sizeof buf, &n);
  return std::string(buf, n);
#else
  return {};
#endif
}

#if defined(GRIDCORE_INFER)
// The segmenter's refusals: each with its status and, where a file is at fault, a detail naming
// the file and what is wrong.
static void segmenter_checks(const std::string &models) {
  const std::string fixture = models + "/fixture-m3l-ido.onnx";
  gridcore_segmenter *s = nullptr;
  expect(gridcore_segmenter_new(nullptr, GRIDCORE_PROVIDER_CPU, 0, 1, 0, nullptr, &s), GRIDCORE_STATUS_NULL_PARAMETER,
         "segmenter_new: NULL path");
  expect(gridcore_segmenter_new(fixture.c_str(), 99, 0, 1, 0, nullptr, &s), GRIDCORE_STATUS_INVALID_ARGUMENT,
         "segmenter_new: unknown provider");
  expect(gridcore_segmenter_new(fixture.c_str(), GRIDCORE_PROVIDER_CPU, 0, 1, 8, nullptr, &s),
         GRIDCORE_STATUS_INVALID_ARGUMENT, "segmenter_new: unknown flag");
  const std::string missing = models + "/no-such-model.onnx";
  expect(gridcore_segmenter_new(missing.c_str(), GRIDCORE_PROVIDER_CPU, 0, 1, 0, nullptr, &s), GRIDCORE_STATUS_MODEL,
         "segmenter_new: missing file");
  expect_true(last_error().find("no-such-model.onnx") != std::string::npos, "the detail names the missing file");
  const char *broken[][2] = {{"wrong-input-name.onnx", "grid"},
                             {"wrong-channel-count.onnx", "[N, 5, 501, 1001]"},
                             {"missing-contract-key.onnx", "semgrid.contract"},
                             {"wrong-output-shape.onnx", "[N, 12, 501, 1001]"}};
  for (const auto &b : broken) {
    const std::string path = models + "/contract/" + b[0];
    expect(gridcore_segmenter_new(path.c_str(), GRIDCORE_PROVIDER_CPU, 0, 1, 0, nullptr, &s), GRIDCORE_STATUS_CONTRACT,
           b[0]);
    const std::string detail = last_error();
    expect_true(detail.find(b[0]) != std::string::npos && detail.find(b[1]) != std::string::npos,
                (std::string("the detail names ") + b[0] + " and " + b[1] + ": " + detail).c_str());
  }
#if !defined(GRIDCORE_INFER_CUDA)
  // A GPU provider this library was built without: an error naming it, never a silent CPU run.
  expect(gridcore_segmenter_new(fixture.c_str(), GRIDCORE_PROVIDER_CUDA, 0, 1, 0, nullptr, &s),
         GRIDCORE_STATUS_PROVIDER, "segmenter_new: cuda in a build without it");
  expect_true(last_error().find("cuda") != std::string::npos, "the detail names cuda");
#endif

  expect(gridcore_segmenter_new(fixture.c_str(), GRIDCORE_PROVIDER_CPU, 0, 1, 0, nullptr, &s), GRIDCORE_STATUS_OK,
         "segmenter_new");
  uint32_t provider = 0;
  expect(gridcore_segmenter_provider(s, &provider), GRIDCORE_STATUS_OK, "segmenter_provider");
  expect_true(provider == GRIDCORE_PROVIDER_CPU, "runs on the CPU");
  gridcore_mapper *m = nullptr;
  expect(gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0f, &m), GRIDCORE_STATUS_OK, "mapper for the segmenter");
  std::vector<uint8_t> classes(GRIDCORE_CELLS + 1, 200);
  std::vector<float> probs(12 * GRIDCORE_CELLS);
  expect(gridcore_segmenter_segment(s, m, classes.data(), GRIDCORE_CELLS - 1, nullptr, 0), GRIDCORE_STATUS_BUFFER_TOO_SMALL,
         "segment: class buffer one short");
  expect(gridcore_segmenter_segment(s, m, classes.data(), GRIDCORE_CELLS, probs.data(), probs.size() - 1),
         GRIDCORE_STATUS_BUFFER_TOO_SMALL, "segment: probability buffer one short");
  expect(gridcore_segmenter_segment(s, reinterpret_cast<gridcore_mapper *>(s), classes.data(), classes.size(), nullptr, 0),
         GRIDCORE_STATUS_INVALID_HANDLE, "segment: a segmenter handle is not a mapper");
  expect(gridcore_segmenter_segment(reinterpret_cast<gridcore_segmenter *>(m), m, classes.data(), classes.size(), nullptr,
                                    0),
         GRIDCORE_STATUS_INVALID_HANDLE, "segment: a mapper handle is not a segmenter");
  // An empty scan's layers, classes written into exactly GRIDCORE_CELLS bytes, the rest untouched.
  expect(gridcore_mapper_compute(m, nullptr, 0, 16, 0, 4, 8, 12, nullptr), GRIDCORE_STATUS_OK, "empty scan");
  expect(gridcore_segmenter_segment(s, m, classes.data(), classes.size(), probs.data(), probs.size()), GRIDCORE_STATUS_OK,
         "segment");
  bool ids = true;
  for (size_t i = 0; i < GRIDCORE_CELLS; ++i) ids = ids && classes[i] < 12;
  expect_true(ids && classes[GRIDCORE_CELLS] == 200, "class ids 0-11 in GRIDCORE_CELLS bytes, nothing beyond");
  double sum = 0;
  for (size_t k = 0; k < 12; ++k) sum += probs[k * GRIDCORE_CELLS + 1234];
  expect_true(std::fabs(sum - 1.0) < 1e-5, "a cell's probabilities sum to 1");
  std::vector<float> layers(2 * GRIDCORE_LAYERS * GRIDCORE_CELLS);
  expect(gridcore_segmenter_segment_layers(s, layers.data(), layers.size() - 1, 2, classes.data(), classes.size(), nullptr, 0),
         GRIDCORE_STATUS_BUFFER_TOO_SMALL, "segment_layers: layers one short of two scans");
  expect(gridcore_segmenter_segment_layers(s, layers.data(), layers.size(), 2, classes.data(), classes.size(), nullptr, 0),
         GRIDCORE_STATUS_BUFFER_TOO_SMALL, "segment_layers: class buffer of one scan for two");
  expect(gridcore_segmenter_segment_layers(s, layers.data(), layers.size(), std::numeric_limits<size_t>::max() / 4,
                                           classes.data(), classes.size(), nullptr, 0),
         GRIDCORE_STATUS_SIZE_OVERFLOW, "segment_layers: batch * layers overflows");
  expect(gridcore_segmenter_segment_layers(s, layers.data(), layers.size(), 0, classes.data(), 0, nullptr, 0),
         GRIDCORE_STATUS_OK, "segment_layers: an empty batch");
  // Stale handles: free(a); b = new(); segment(a) is INVALID_HANDLE, a second free(a) is ignored.
  gridcore_segmenter_free(s);
  gridcore_segmenter *s2 = nullptr;
  expect(gridcore_segmenter_new(fixture.c_str(), GRIDCORE_PROVIDER_CPU, 0, 1, 0, nullptr, &s2), GRIDCORE_STATUS_OK,
         "segmenter b after free(a)");
  expect(gridcore_segmenter_segment(s, m, classes.data(), classes.size(), nullptr, 0), GRIDCORE_STATUS_INVALID_HANDLE,
         "segment(a) after b = new()");
  gridcore_segmenter_free(s);
  expect(gridcore_segmenter_provider(s2, &provider), GRIDCORE_STATUS_OK, "b lives after a double free(a)");
  gridcore_segmenter_free(s2);
  gridcore_segmenter_free(nullptr);
  gridcore_mapper_free(m);
}
#endif

int main(int argc, char **argv) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  // Two good points, one NaN point, one infinite point (x, y, z, intensity).
  const float pts[16] = {3, 0, -1, 0.5f, -10, 20, 1, 0.1f, nan, 1, 1, 1, 1, inf, 0, 0};
  const auto *bytes = reinterpret_cast<const uint8_t *>(pts);
  std::vector<float> out(GRIDCORE_LAYERS * GRIDCORE_CELLS);
  size_t n = 0;
  gridcore_stats stats{};

  expect(gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0f, nullptr), GRIDCORE_STATUS_NULL_PARAMETER, "new: NULL out");
  gridcore_mapper *m = nullptr;
  expect(gridcore_mapper_new(7, 0.0f, &m), GRIDCORE_STATUS_INVALID_ARGUMENT, "new: unknown mode");
  expect(gridcore_mapper_new(GRIDCORE_MODE_EXACT, nan, &m), GRIDCORE_STATUS_INVALID_ARGUMENT, "new: NaN height offset");
  expect(gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0f, &m), GRIDCORE_STATUS_OK, "new");

  expect(gridcore_mapper_compute(nullptr, bytes, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_NULL_PARAMETER, "compute: NULL mapper");
  expect(gridcore_mapper_compute(m, nullptr, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_NULL_PARAMETER, "compute: NULL points");
  expect(gridcore_mapper_compute(m, bytes, 4, 12, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_INVALID_ARGUMENT, "compute: stride smaller than the fields");
  expect(gridcore_mapper_compute(m, bytes, 4, 0, 0, 0, 0, 0, &stats), GRIDCORE_STATUS_INVALID_ARGUMENT, "compute: zero stride");
  expect(gridcore_mapper_compute(m, bytes, 4, 16, 0, 4, 8, 13, &stats), GRIDCORE_STATUS_INVALID_ARGUMENT, "compute: offset outside the stride");
  expect(gridcore_mapper_compute(m, bytes, std::numeric_limits<size_t>::max() / 8, 16, 0, 4, 8, 12, &stats),
         GRIDCORE_STATUS_SIZE_OVERFLOW, "compute: count * stride overflows");

  // A zero count is a valid, empty scan (points may then be NULL).
  expect(gridcore_mapper_compute(m, nullptr, 0, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_OK, "compute: zero count");
  expect(gridcore_mapper_layers(m, out.data(), out.size(), &n), GRIDCORE_STATUS_OK, "layers after empty scan");
  bool empty = std::isnan(out[0]) && out[3 * GRIDCORE_CELLS] == 0.0f;
  expect_true(empty && stats.points == 0, "zero count gives empty layers");

  // NaN and infinite coordinates are skipped and counted, not errors.
  expect(gridcore_mapper_compute(m, bytes, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_OK, "compute: with NaN / inf points");
  expect_true(stats.points == 4 && stats.used == 2 && stats.skipped_non_finite == 2, "NaN / inf points counted as skipped");
  gridcore_stats again{};
  expect(gridcore_mapper_stats(m, &again), GRIDCORE_STATUS_OK, "stats");
  expect_true(again.used == stats.used, "stats match compute");

  expect(gridcore_mapper_layers(m, out.data(), out.size() - 1, &n), GRIDCORE_STATUS_BUFFER_TOO_SMALL, "layers: buffer shorter than the grid");
  expect(gridcore_mapper_layer(m, 0, out.data(), GRIDCORE_CELLS - 1, &n), GRIDCORE_STATUS_BUFFER_TOO_SMALL, "layer: buffer shorter than the grid");
  expect(gridcore_mapper_layer(m, 5, out.data(), out.size(), &n), GRIDCORE_STATUS_INVALID_ARGUMENT, "layer: no such layer");
  expect(gridcore_mapper_layer(m, 0, nullptr, out.size(), &n), GRIDCORE_STATUS_NULL_PARAMETER, "layer: NULL out");
  expect(gridcore_mapper_layer(m, 0, out.data(), out.size(), nullptr), GRIDCORE_STATUS_NULL_PARAMETER, "layer: NULL out_n");
  const float *view = nullptr;
  size_t len = 0;
  expect(gridcore_mapper_layer_view(m, 9, &view, &len), GRIDCORE_STATUS_INVALID_ARGUMENT, "view: no such layer");
  expect(gridcore_mapper_layer_view(m, 3, &view, &len), GRIDCORE_STATUS_OK, "view");
  expect_true(view != nullptr && len == GRIDCORE_CELLS, "view covers the grid");

  std::vector<uint8_t> grid(GRIDCORE_CELLS);
  const uint32_t labels[4] = {10, 40, 40, 252};
  size_t labelled = 0;
  gridcore_encoder *enc = nullptr;
  expect(gridcore_encoder_new(nullptr), GRIDCORE_STATUS_NULL_PARAMETER, "encoder: NULL out");
  expect(gridcore_encoder_new(&enc), GRIDCORE_STATUS_OK, "encoder");
  expect(gridcore_encoder_encode(enc, bytes, 4, 16, 0, 4, 8, 12, nullptr, grid.data(), grid.size(), &labelled),
         GRIDCORE_STATUS_NULL_PARAMETER, "encode: NULL labels");
  expect(gridcore_encoder_encode(enc, bytes, 4, 16, 0, 4, 8, 12, labels, grid.data(), grid.size() - 1, &labelled),
         GRIDCORE_STATUS_BUFFER_TOO_SMALL, "encode: buffer shorter than the grid");
  expect(gridcore_encoder_encode(enc, bytes, 4, 12, 0, 4, 8, 12, labels, grid.data(), grid.size(), &labelled),
         GRIDCORE_STATUS_INVALID_ARGUMENT, "encode: stride smaller than the fields");
  expect(gridcore_encoder_encode(enc, bytes, std::numeric_limits<size_t>::max() / 8, 16, 0, 4, 8, 12, labels, grid.data(),
                                 grid.size(), &labelled),
         GRIDCORE_STATUS_SIZE_OVERFLOW, "encode: count * stride overflows");
  expect(gridcore_encoder_encode(enc, bytes, 4, 16, 0, 4, 8, 12, labels, grid.data(), grid.size(), &labelled), GRIDCORE_STATUS_OK, "encode");
  expect_true(labelled == 2, "encode: two labelled cells (the NaN and inf points are skipped)");
  // A NaN intensity: the layers skip the point, so label encoding must too.
  const float nan_intensity[4] = {3, 0, -1, nan};
  const uint32_t road[1] = {40};
  expect(gridcore_encoder_encode(enc, reinterpret_cast<const uint8_t *>(nan_intensity), 1, 16, 0, 4, 8, 12, road, grid.data(),
                                 grid.size(), &labelled),
         GRIDCORE_STATUS_OK, "encode: NaN intensity");
  expect_true(labelled == 0, "encode: a point with a NaN intensity labels no cell");
  // The encoder is reused: an empty scan after a full one labels nothing.
  expect(gridcore_encoder_encode(enc, nullptr, 0, 16, 0, 4, 8, 12, nullptr, grid.data(), grid.size(), &labelled), GRIDCORE_STATUS_OK,
         "encode: empty scan");
  expect_true(labelled == 0 && grid[0] == GRIDCORE_UNLABELED, "encode: counts cleared between calls");
  gridcore_encoder_free(enc);
  expect(gridcore_encoder_encode(enc, bytes, 4, 16, 0, 4, 8, 12, labels, grid.data(), grid.size(), &labelled),
         GRIDCORE_STATUS_INVALID_HANDLE, "encode: freed encoder");
  gridcore_encoder_free(enc);

  char msg[8];
  expect(gridcore_status_message(GRIDCORE_STATUS_NULL_PARAMETER, msg, sizeof msg, &n), GRIDCORE_STATUS_BUFFER_TOO_SMALL, "message: truncated");
  expect_true(n == 7 && msg[7] == '\0', "message: NUL-terminated");
  expect(gridcore_status_message(GRIDCORE_STATUS_OK, nullptr, 8, &n), GRIDCORE_STATUS_NULL_PARAMETER, "message: NULL buffer");

  // Freed and never-created handles are detected, not dereferenced.
  gridcore_mapper_free(m);
  expect(gridcore_mapper_compute(m, bytes, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_INVALID_HANDLE, "compute: freed handle");
  expect(gridcore_mapper_stats(m, &stats), GRIDCORE_STATUS_INVALID_HANDLE, "stats: freed handle");
  // The sequence that reused a freed mapper's address: free(a); b = new(); compute(a). The
  // stale handle must not reach b, nor a second free(a) free it.
  gridcore_mapper *b = nullptr;
  expect(gridcore_mapper_new(GRIDCORE_MODE_EXACT, 0.0f, &b), GRIDCORE_STATUS_OK, "new b after free(a)");
  expect_true(b != m, "b is not a's handle");
  expect(gridcore_mapper_compute(m, bytes, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_INVALID_HANDLE, "compute(a) after b = new()");
  expect(gridcore_mapper_compute(b, bytes, 2, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_OK, "compute(b)");
  gridcore_mapper_free(m);  // a second free is ignored: b lives on
  gridcore_stats b_stats{};
  expect(gridcore_mapper_stats(b, &b_stats), GRIDCORE_STATUS_OK, "stats(b) after a double free(a)");
  expect_true(b_stats.points == 2, "b still holds its own scan");
  gridcore_mapper_free(nullptr);
  alignas(16) unsigned char fake[64] = {};
  auto *never = reinterpret_cast<gridcore_mapper *>(fake);
  expect(gridcore_mapper_layer(never, 0, out.data(), out.size(), &n), GRIDCORE_STATUS_INVALID_HANDLE, "layer: never-created handle");
  // A handle of another kind is not a mapper.
  gridcore_polar_table *table = nullptr;
  expect(gridcore_polar_table_new(&table), GRIDCORE_STATUS_OK, "polar table");
  expect(gridcore_mapper_stats(reinterpret_cast<gridcore_mapper *>(table), &stats), GRIDCORE_STATUS_INVALID_HANDLE,
         "stats: a table handle is not a mapper");
  expect(gridcore_mapper_new_polar(reinterpret_cast<gridcore_polar_table *>(b), 0.0f, &m), GRIDCORE_STATUS_INVALID_HANDLE,
         "new_polar: a mapper handle is not a table");
  expect(gridcore_mapper_new_polar(table, nan, &m), GRIDCORE_STATUS_INVALID_ARGUMENT, "new_polar: NaN height offset");
  // Two polar mappers share the table, which may be released before them.
  gridcore_mapper *p1 = nullptr, *p2 = nullptr;
  expect(gridcore_mapper_new_polar(table, 0.0f, &p1), GRIDCORE_STATUS_OK, "new_polar 1");
  expect(gridcore_mapper_new_polar(table, 1.73f, &p2), GRIDCORE_STATUS_OK, "new_polar 2");
  gridcore_polar_table_free(table);
  gridcore_polar_table_free(table);  // ignored
  expect(gridcore_mapper_new_polar(table, 0.0f, &m), GRIDCORE_STATUS_INVALID_HANDLE, "new_polar: freed table");
  expect(gridcore_mapper_compute(p1, bytes, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_OK, "compute on a shared table after its free");
  expect(gridcore_mapper_compute(p2, bytes, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_OK, "compute on the second mapper");
  expect(gridcore_mapper_layer_view(p2, 4, &view, &len), GRIDCORE_STATUS_OK, "view of polar min observed height");
  // A scan in parts: 1-16 threads; the same layers as one thread.
  expect(gridcore_mapper_compute_parallel(p2, bytes, 4, 16, 0, 4, 8, 12, 0, &stats), GRIDCORE_STATUS_INVALID_ARGUMENT,
         "compute_parallel: 0 threads");
  expect(gridcore_mapper_compute_parallel(p2, bytes, 4, 16, 0, 4, 8, 12, 17, &stats), GRIDCORE_STATUS_INVALID_ARGUMENT,
         "compute_parallel: 17 threads");
  expect(gridcore_mapper_compute_parallel(p2, bytes, 4, 12, 0, 4, 8, 12, 2, &stats), GRIDCORE_STATUS_INVALID_ARGUMENT,
         "compute_parallel: stride smaller than the fields");
  expect(gridcore_mapper_compute_parallel(p2, bytes, 4, 16, 0, 4, 8, 12, 3, &stats), GRIDCORE_STATUS_OK,
         "compute_parallel: polar, 3 threads");
  expect_true(stats.points == 4 && stats.used == 2, "compute_parallel: stats");
  std::vector<float> one(GRIDCORE_LAYERS * GRIDCORE_CELLS), three(GRIDCORE_LAYERS * GRIDCORE_CELLS);
  expect(gridcore_mapper_layers(p2, three.data(), three.size(), &n), GRIDCORE_STATUS_OK, "layers after 3 threads");
  expect(gridcore_mapper_compute(p2, bytes, 4, 16, 0, 4, 8, 12, &stats), GRIDCORE_STATUS_OK, "compute: one thread");
  expect(gridcore_mapper_layers(p2, one.data(), one.size(), &n), GRIDCORE_STATUS_OK, "layers after one thread");
  expect_true(std::memcmp(one.data(), three.data(), one.size() * sizeof(float)) == 0, "3 threads give one thread's bits");
  gridcore_mapper_free(p1);
  gridcore_mapper_free(p2);
  expect(gridcore_mapper_compute_parallel(p2, bytes, 4, 16, 0, 4, 8, 12, 2, &stats), GRIDCORE_STATUS_INVALID_HANDLE,
         "compute_parallel: freed mapper");
  gridcore_mapper_free(b);

#if defined(GRIDCORE_INFER)
  if (argc > 1) {
    segmenter_checks(argv[1]);
  } else {
    ++failed;
    std::cerr << "FAIL this library has the segmenter: give the models folder (bad_input MODELS_DIR)\n";
  }
#else
  (void)argc;
  (void)argv;
  expect_true(last_error().empty(), "no segmenter in this library");
#endif
  std::cout << "bad_input: " << passed << " passed, " << failed << " failed\n";
  return failed == 0 ? 0 : 1;
}
