// plain_exact: the five layers of a KITTI .bin scan by a plain Amanatides-Woo program, written
// from the definitions without gridcore: the baseline that exact mode's speed is compared with.
//   plain_exact SCAN.bin OUT_DIR [--bench N]
// Writes OUT_DIR/layers.npy (float32 (5, 501, 1001), as `semgrid layers`); with --bench N it
// computes the layers N more times and prints a line in the format of `semgrid bench layers`
// (mode=plain). It uses gridcore's header only for the grid's size and the .npy writer of the
// examples; it calls no gridcore function.
//
// "Plain": what a first implementation would do. Every plane is filled at the start of a scan;
// each point is binned into the sparse layers with a branch on its cell's first point; its ray
// is walked with one f64 traversal and branches for every decision (the step, the end, the
// minimum), the counts are float additions. Same definitions as gridcore's exact mode: f64 grid
// coordinates `((x + 50.05) / 0.1, (25.05 - y) / 0.1)`, heights `0.0 + z` rounded once to f32,
// the point's own cell not a transmission, rays of points outside the grid clipped at its
// border, a corner crossed diagonally. On the scans of the tests its layers are gridcore's, bit
// for bit.
#include "common.hpp"

#include <algorithm>
#include <iostream>

namespace {

constexpr int kRows = static_cast<int>(GRIDCORE_ROWS);
constexpr int kCols = static_cast<int>(GRIDCORE_COLS);
constexpr size_t kCells = GRIDCORE_CELLS;

struct Planes {
  std::vector<float> intensity, lo, hi, obs, minh;
  std::vector<unsigned> count;
  Planes() : intensity(kCells), lo(kCells), hi(kCells), obs(kCells), minh(kCells), count(kCells) {}
};

void compute(const std::vector<float> &pts, Planes &p) {
  std::fill(p.intensity.begin(), p.intensity.end(), NAN);
  std::fill(p.lo.begin(), p.lo.end(), NAN);
  std::fill(p.hi.begin(), p.hi.end(), NAN);
  std::fill(p.obs.begin(), p.obs.end(), 0.0f);
  std::fill(p.minh.begin(), p.minh.end(), NAN);
  std::fill(p.count.begin(), p.count.end(), 0u);
  // The sensor's grid coordinates: cell (250, 500).
  const double u0 = (0.0 + 50.05) / 0.1, v0 = (25.05 - 0.0) / 0.1;
  for (size_t i = 0; i + 3 < pts.size(); i += 4) {
    const float x = pts[i], y = pts[i + 1], z = pts[i + 2], in = pts[i + 3];
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z) || !std::isfinite(in)) continue;
    const double u1 = (static_cast<double>(x) + 50.05) / 0.1, v1 = (25.05 - static_cast<double>(y)) / 0.1;
    const double fc = std::floor(u1), fr = std::floor(v1);
    const bool inside = fc >= 0 && fc < kCols && fr >= 0 && fr < kRows;
    // Saturating, as only the steps are compared with them when the point is outside.
    const long ec = static_cast<long>(std::clamp(fc, -2.0, kCols + 1.0));
    const long er = static_cast<long>(std::clamp(fr, -2.0, kRows + 1.0));
    const double zf = z;
    if (inside) {
      const size_t c = static_cast<size_t>(er * kCols + ec);
      const float h = static_cast<float>(0.0 + zf);
      if (p.count[c] == 0) {
        p.intensity[c] = in;
        p.lo[c] = h;
        p.hi[c] = h;
      } else {
        p.intensity[c] += in;
        p.lo[c] = std::min(p.lo[c], h);
        p.hi[c] = std::max(p.hi[c], h);
      }
      p.count[c]++;
    }
    const double du = u1 - u0, dv = v1 - v0;
    if (du == 0 && dv == 0) continue;
    long col = 500, row = 250;
    const long sc = du > 0 ? 1 : -1, sr = dv > 0 ? 1 : -1;
    double tmc = du == 0 ? INFINITY : ((du > 0 ? col + 1 : col) - u0) / du;
    double tmr = dv == 0 ? INFINITY : ((dv > 0 ? row + 1 : row) - v0) / dv;
    const double tdc = du == 0 ? INFINITY : 1.0 / std::fabs(du);
    const double tdr = dv == 0 ? INFINITY : 1.0 / std::fabs(dv);
    double te = 0;
    while (true) {
      if (inside && col == ec && row == er) break;
      // The lowest height in the cell: at its exit going down, at its entry otherwise.
      const double tx = std::min(std::min(tmc, tmr), 1.0);
      const double t = zf < 0 ? tx : te;
      const size_t c = static_cast<size_t>(row * kCols + col);
      p.obs[c] += 1.0f;
      const float h = static_cast<float>(0.0 + zf * t);
      if (!(p.minh[c] <= h)) p.minh[c] = h;
      // Never past the point's column or row; a tie (a corner) steps diagonally.
      bool gc = tmc <= tmr && col != ec, gr = tmr <= tmc && row != er;
      if (!gc && !gr) {
        if (col == ec)
          gr = true;
        else
          gc = true;
      }
      if (gc) {
        col += sc;
        if (col < 0 || col >= kCols) break;
        te = tmc;
        tmc += tdc;
      }
      if (gr) {
        row += sr;
        if (row < 0 || row >= kRows) break;
        te = std::max(te, tmr);
        tmr += tdr;
      }
    }
  }
  for (size_t c = 0; c < kCells; c++)
    if (p.count[c] > 1) p.intensity[c] /= static_cast<float>(p.count[c]);
}

}  // namespace

int main(int argc, char **argv) {
  const char *usage = "usage: plain_exact SCAN.bin OUT_DIR [--bench N]\n";
  if (argc < 3) {
    std::cerr << usage;
    return 2;
  }
  try {
    const std::string scan = argv[1], out = argv[2];
    example::Args args(argc, argv, 3);
    const int reps = static_cast<int>(args.option("--bench", 0, 1, 1000000));
    args.finish();
    const std::vector<float> pts = example::read_kitti(scan);
    Planes p;
    compute(pts, p);
    std::vector<float> layers;
    layers.reserve(GRIDCORE_LAYERS * kCells);
    for (const auto *plane : {&p.intensity, &p.lo, &p.hi, &p.obs, &p.minh})
      layers.insert(layers.end(), plane->begin(), plane->end());
    example::write_npy(out + "/layers.npy", layers, GRIDCORE_LAYERS);
    example::bench_layers(reps, "plain", pts.size() / 4, [&] { compute(pts, p); });
    return 0;
  } catch (const example::UsageError &e) {
    std::cerr << "plain_exact: " << e.what() << "\n" << usage;
    return 2;
  } catch (const std::exception &e) {
    std::cerr << "plain_exact: error: " << e.what() << "\n";
    return 1;
  }
}
