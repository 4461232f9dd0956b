// cloud_check_test: `check_cloud` (the ROS node's input check) on well-formed and malformed
// PointCloud2 descriptions, without ROS; run under AddressSanitizer + UBSan by the tests.
#include "cloud_check.hpp"

#include <iostream>
#include <string>
#include <vector>

namespace {

// The members of sensor_msgs/PointCloud2 that check_cloud reads.
struct Field {
  std::string name;
  uint32_t offset;
  uint8_t datatype;
  uint32_t count;
};
struct Cloud {
  uint32_t height = 1, width = 0;
  std::vector<Field> fields;
  bool is_bigendian = false;
  uint32_t point_step = 16, row_step = 0;
  std::vector<uint8_t> data;
};

Cloud good(uint32_t width) {
  Cloud c;
  c.width = width;
  c.fields = {{"x", 0, 7, 1}, {"y", 4, 7, 1}, {"z", 8, 7, 1}, {"intensity", 12, 7, 1}};
  c.is_bigendian = example::host_is_big_endian();
  c.row_step = 16 * width;
  c.data.resize(16 * width);
  return c;
}

int passed = 0, failed = 0;

void expect(const Cloud &c, bool ok, const char *what) {
  example::CloudLayout layout;
  const char *why = example::check_cloud(c, &layout);
  if ((why == nullptr) == ok) {
    ++passed;
  } else {
    ++failed;
    std::cerr << "FAIL " << what << ": " << (why ? why : "accepted") << "\n";
  }
}

}  // namespace

int main() {
  expect(good(100), true, "a well-formed cloud");
  expect(good(0), true, "an empty cloud");
  Cloud c = good(100);
  c.data.resize(c.data.size() - 1);
  expect(c, false, "truncated data");
  c = good(100);
  c.point_step = 0;
  expect(c, false, "point_step 0");
  c = good(100);
  c.fields[3].offset = 13;
  expect(c, false, "intensity offset past point_step");
  c = good(100);
  c.fields[0].offset = 0xffffffffu;
  expect(c, false, "an offset near 2^32 (offset + 4 wraps in 32 bits)");
  c = good(100);
  c.fields[3].datatype = 8;  // FLOAT64
  expect(c, false, "intensity as float64");
  c = good(100);
  c.fields[1].count = 3;
  expect(c, false, "y with count 3");
  c = good(100);
  c.fields.pop_back();
  expect(c, false, "no intensity field");
  c = good(100);
  c.is_bigendian = !c.is_bigendian;
  expect(c, false, "foreign byte order");
  // width * point_step wraps to 16 in 32 bits; the old node passed this count to gridcore.
  c = good(2);
  c.width = (1u << 28) + 1;
  c.row_step = 16;
  expect(c, false, "width * point_step overflowing 32 bits");
  c = good(2);
  c.width = 0xffffffffu;
  c.height = 0xffffffffu;
  c.point_step = 0xfffffff0u;
  c.row_step = 0xffffffffu;
  c.fields = {{"x", 0, 7, 1}, {"y", 4, 7, 1}, {"z", 8, 7, 1}, {"intensity", 12, 7, 1}};
  expect(c, false, "width, height, point_step and row_step near 2^32");
  c = good(50);
  c.height = 2;
  c.row_step = 16 * 50 - 1;
  c.data.resize(2 * 16 * 50);
  expect(c, false, "row_step smaller than a row of points");
  // Padded rows: valid, and the layout says so.
  c = good(50);
  c.height = 2;
  c.row_step = 16 * 50 + 8;
  c.data.resize(c.row_step + 16 * 50);
  expect(c, true, "two rows padded by 8 bytes");
  example::CloudLayout layout;
  const bool padded = example::check_cloud(c, &layout) == nullptr && layout.padded_rows() && layout.count == 100 &&
                      layout.row_bytes == 800 && layout.row_step == 808;
  if (padded) {
    ++passed;
  } else {
    ++failed;
    std::cerr << "FAIL padded layout\n";
  }
  c.data.resize(c.data.size() - 1);
  expect(c, false, "padded rows, last row truncated");
  // One row: row_step must still cover the row's points.
  c = good(100);
  c.row_step = 0;
  expect(c, false, "one row with row_step 0");
  c = good(100);
  c.row_step = 16 * 100 + 4;
  c.data.resize(c.row_step);
  expect(c, true, "one row with padding after it");
  // A duplicate field name: the first counts.
  c = good(100);
  c.fields.push_back({"x", 200, 2, 1});
  expect(c, true, "a later duplicate of x is ignored");

  std::cout << "cloud_check: " << passed << " passed, " << failed << " failed\n";
  return failed == 0 ? 0 : 1;
}
