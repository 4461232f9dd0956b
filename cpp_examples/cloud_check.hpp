// Checks a sensor_msgs/PointCloud2 before a byte of it is read: every size in 64-bit
// arithmetic, every field offset inside point_step, the datatypes and byte order, the data
// length against what width, height, point_step and row_step promise. A cloud from any
// publisher on the network is untrusted input.
//
// Header-only and independent of ROS: `check_cloud` takes any message type with the members of
// sensor_msgs/PointCloud2 (width, height, point_step, row_step, is_bigendian, data, fields with
// name, offset, datatype, count), so that `cloud_check_test` runs it without ROS.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>

namespace example {

// sensor_msgs/PointField::FLOAT32.
constexpr uint8_t kFloat32 = 7;

// Where the four fields are, once a cloud passed `check_cloud`.
struct CloudLayout {
  size_t count = 0;       // points: width * height
  size_t point_step = 0;  // bytes per point
  size_t offsets[4] = {0, 0, 0, 0};  // x, y, z, intensity
  size_t rows = 0;        // height
  size_t row_bytes = 0;   // width * point_step: the bytes of one row that hold points
  size_t row_step = 0;    // bytes from one row to the next
  // Rows with padding after their points (row_step > row_bytes and more than one row): the
  // points are not one strided block, so they must be compacted before gridcore reads them.
  bool padded_rows() const { return rows > 1 && row_step != row_bytes; }
};

inline bool host_is_big_endian() {
  const uint16_t one = 1;
  unsigned char first = 0;
  std::memcpy(&first, &one, 1);
  return first == 0;
}

// Returns nullptr and fills `out` when the cloud can be read safely, else what is wrong (a
// static string).
template <class Cloud>
const char *check_cloud(const Cloud &msg, CloudLayout *out) {
  const char *const names[4] = {"x", "y", "z", "intensity"};
  const uint64_t point_step = msg.point_step;
  if (point_step == 0) return "point_step is 0";
  if (static_cast<bool>(msg.is_bigendian) != host_is_big_endian()) return "byte order differs from this machine's";
  for (int k = 0; k < 4; ++k) {
    bool found = false;
    for (const auto &f : msg.fields) {
      if (f.name != names[k]) continue;
      // The first field of that name counts; a later duplicate is ignored.
      if (f.datatype != kFloat32) return "a field x, y, z or intensity is not float32";
      if (f.count > 1) return "a field x, y, z or intensity has count > 1";
      if (static_cast<uint64_t>(f.offset) + 4 > point_step) return "a field offset reaches past point_step";
      out->offsets[k] = f.offset;
      found = true;
      break;
    }
    if (!found) return "missing one of the float32 fields x, y, z, intensity";
  }
  const uint64_t width = msg.width, height = msg.height, row_step = msg.row_step;
  const uint64_t row_bytes = width * point_step;  // < 2^64: both factors < 2^32
  const uint64_t count = width * height;
  out->point_step = static_cast<size_t>(point_step);
  out->rows = static_cast<size_t>(height);
  out->row_step = static_cast<size_t>(row_step);
  out->row_bytes = 0;
  out->count = 0;
  if (count == 0) return nullptr;  // an empty cloud: empty layers
  if (row_step < row_bytes) return "row_step is smaller than width * point_step";
  // Bytes needed: (height - 1) rows of row_step, then one row of points.
  uint64_t need = 0;
  if (__builtin_mul_overflow(height - 1, row_step, &need) || __builtin_add_overflow(need, row_bytes, &need)) {
    return "height * row_step overflows 64 bits";
  }
  if (need > std::numeric_limits<size_t>::max() || count > std::numeric_limits<size_t>::max()) {
    return "cloud larger than the address space";
  }
  if (static_cast<uint64_t>(msg.data.size()) < need) return "data is shorter than width, height and row_step say";
  out->row_bytes = static_cast<size_t>(row_bytes);
  out->count = static_cast<size_t>(count);
  return nullptr;
}

}  // namespace example
