// Helpers shared by the examples: KITTI .bin reading, .npy / PGM writing, status checks, the
// command line.
#pragma once

#include <gridcore.h>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace example {

// Throws with the library's message when a call fails.
inline void check(gridcore_status s, const char *what) {
  if (s == GRIDCORE_STATUS_OK) return;
  char msg[128];
  size_t n = 0;
  gridcore_status_message(s, msg, sizeof msg, &n);
  throw std::runtime_error(std::string(what) + ": " + msg + " (status " + std::to_string(static_cast<unsigned>(s)) + ")");
}

// Reads a KITTI .bin scan: packed float32 x, y, z, remission.
inline std::vector<float> read_kitti(const std::string &path) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw std::runtime_error(path + ": cannot read");
  const auto size = static_cast<size_t>(f.tellg());
  if (size % 16 != 0) throw std::runtime_error(path + ": size is not a multiple of 16 bytes");
  std::vector<float> v(size / 4);
  f.seekg(0);
  f.read(reinterpret_cast<char *>(v.data()), static_cast<std::streamsize>(size));
  return v;
}

// Writes a C-order .npy of shape (planes, rows, cols), or (rows, cols) when planes is 0, of
// `count` elements of type `descr` ('<f4', '|u1') at `data`.
inline void write_npy_raw(const std::string &path, const void *data, size_t count, size_t elem_size, const char *descr,
                          size_t planes) {
  const std::string grid = std::to_string(GRIDCORE_ROWS) + ", " + std::to_string(GRIDCORE_COLS);
  const std::string shape = planes == 0 ? grid : std::to_string(planes) + ", " + grid;
  std::string header = std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': (" + shape + "), }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::ofstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(path + ": cannot write");
  const unsigned char magic[8] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
  f.write(reinterpret_cast<const char *>(magic), 8);
  const uint16_t len = static_cast<uint16_t>(header.size());
  f.put(static_cast<char>(len & 0xff));
  f.put(static_cast<char>(len >> 8));
  f.write(header.data(), static_cast<std::streamsize>(header.size()));
  f.write(static_cast<const char *>(data), static_cast<std::streamsize>(count * elem_size));
  if (!f) throw std::runtime_error(path + ": write failed");
}

// Writes a C-order float32 .npy of shape (layers, rows, cols).
inline void write_npy(const std::string &path, const std::vector<float> &data, size_t layers) {
  write_npy_raw(path, data.data(), data.size(), sizeof(float), "<f4", layers);
}

// Writes a uint8 (rows, cols) .npy: a class grid, as `semgrid predict` writes it.
inline void write_npy_u8(const std::string &path, const std::vector<uint8_t> &grid) {
  write_npy_raw(path, grid.data(), grid.size(), 1, "|u1", 0);
}

// Writes one layer as an 8-bit PGM, `lo`..`hi` mapped to 1..255, NaN (no data) to 0.
inline void write_pgm(const std::string &path, const float *layer, float lo, float hi) {
  std::ofstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(path + ": cannot write");
  f << "P5\n" << GRIDCORE_COLS << ' ' << GRIDCORE_ROWS << "\n255\n";
  for (size_t i = 0; i < GRIDCORE_CELLS; ++i) {
    const float v = layer[i];
    unsigned char px = 0;
    if (!std::isnan(v)) {
      const float t = (v - lo) / (hi - lo);
      px = static_cast<unsigned char>(1 + 254 * std::fmin(1.0f, std::fmax(0.0f, t)));
    }
    f.put(static_cast<char>(px));
  }
}

// A command line's mistake: the examples print it with their usage line and exit with 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The optional arguments of an example's command line (those after its positional ones): the
// mode word `exact` or `polar`, flags, and options with a whole-number value. Each call takes
// what it names; `finish` refuses whatever no call took, so that a misspelt mode or option is
// an error, not a silent default.
class Args {
 public:
  Args(int argc, char **argv, int first) {
    for (int i = first; i < argc; ++i) args_.emplace_back(argv[i]);
    taken_.assign(args_.size(), false);
  }

  // True for `polar`, false for `exact` or neither; both is an error.
  bool polar() {
    const bool exact = take("exact"), polar = take("polar");
    if (exact && polar) throw UsageError("exact and polar both given");
    return polar;
  }

  // Whether the flag `name` is there.
  bool flag(const char *name) { return take(name); }

  // The whole number after `name`, from `lo` to `hi`; `fallback` when `name` is absent.
  long option(const char *name, long fallback, long lo, long hi) {
    for (size_t i = 0; i < args_.size(); ++i) {
      if (taken_[i] || args_[i] != name) continue;
      const std::string range = "a whole number from " + std::to_string(lo) + " to " + std::to_string(hi);
      if (i + 1 == args_.size()) throw UsageError(std::string(name) + ": expected " + range + " after it");
      const std::string &text = args_[i + 1];
      char *end = nullptr;
      errno = 0;
      const long v = std::strtol(text.c_str(), &end, 10);
      if (text.empty() || *end != '\0' || errno != 0 || v < lo || v > hi)
        throw UsageError(std::string(name) + ": expected " + range + ", got '" + text + "'");
      taken_[i] = taken_[i + 1] = true;
      return v;
    }
    return fallback;
  }

  // Refuses the first argument that no call took.
  void finish() const {
    for (size_t i = 0; i < args_.size(); ++i)
      if (!taken_[i]) throw UsageError("unknown argument '" + args_[i] + "'");
  }

 private:
  bool take(const char *word) {
    bool found = false;
    for (size_t i = 0; i < args_.size(); ++i)
      if (!taken_[i] && args_[i] == word) found = taken_[i] = true;
    return found;
  }

  std::vector<std::string> args_;
  std::vector<bool> taken_;
};

inline const char *const kLayerNames[GRIDCORE_LAYERS] = {"intensity", "min_detected_height", "max_detected_height",
                                                        "observability", "min_observed_height"};

// Times `reps` calls of `run` and prints the line of `semgrid bench layers`
// (`layers mode=MODE points=N median_ms=... min_ms=... max_ms=...`), which the README's
// comparisons and the tests read.
template <typename F>
void bench_layers(int reps, const char *mode, size_t points, F run) {
  if (reps <= 0) return;
  std::vector<double> ms;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    run();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(ms.begin(), ms.end());
  std::printf("layers mode=%s points=%zu median_ms=%.3f min_ms=%.3f max_ms=%.3f\n", mode, points, ms[ms.size() / 2],
              ms.front(), ms.back());
}

}  // namespace example
