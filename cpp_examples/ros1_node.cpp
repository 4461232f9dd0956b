// ros1_node: sensor_msgs/PointCloud2 in, the five grid-map layers out.
//
// Subscribes:  ~input_topic (default "points"), sensor_msgs/PointCloud2 with float32 fields
//              x, y, z, intensity (read in place through the cloud's point_step and offsets;
//              rows padded by row_step are copied together first). Every cloud is checked
//              before it is read (cloud_check.hpp: sizes in 64-bit, data length, offsets,
//              datatypes, byte order); a malformed one is dropped with a throttled error.
// Publishes:   <output_prefix>/<layer> nav_msgs/OccupancyGrid, one per layer (intensity,
//              min_detected_height, max_detected_height, observability, min_observed_height),
//              and <output_prefix>/layers std_msgs/Float32MultiArray with the raw floats
//              (dims layer x row x col, row 0 at +y, NaN kept), all stamped and framed as the input.
// Parameters:  ~input_topic, ~output_prefix (default "grid"), ~mode ("exact" | "polar"),
//              ~height_offset (metres, default 0).
//
// OccupancyGrid scaling (value -> 0..100, -1 for no data): intensity 0..1 -> 0..100; heights
// -3..+3 m (after the height offset) -> 0..100; observability rays, capped at 100. The grid's
// origin is (-50.05, -25.05) m with 0.1 m cells, width 1001 (x), height 501 (y); OccupancyGrid
// rows start at -y, so the rows are flipped relative to gridcore's row-major storage.
#include <gridcore.h>
#include <nav_msgs/OccupancyGrid.h>
#include <ros/ros.h>
#include <sensor_msgs/PointCloud2.h>
#include <std_msgs/Float32MultiArray.h>

#include "cloud_check.hpp"

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

namespace {

const char *const kLayers[GRIDCORE_LAYERS] = {"intensity", "min_detected_height", "max_detected_height", "observability",
                                             "min_observed_height"};

int8_t scale(uint32_t layer, float v) {
  if (std::isnan(v)) return -1;
  float t = 0;
  if (layer == 0) {
    t = v * 100.0f;
  } else if (layer == 3) {
    t = v;
  } else {
    t = (v + 3.0f) / 6.0f * 100.0f;
  }
  return static_cast<int8_t>(std::lround(std::fmin(100.0f, std::fmax(0.0f, t))));
}

class Node {
 public:
  explicit Node(ros::NodeHandle &nh, ros::NodeHandle &pnh) {
    std::string input, prefix, mode;
    double offset = 0.0;
    pnh.param<std::string>("input_topic", input, "points");
    pnh.param<std::string>("output_prefix", prefix, "grid");
    pnh.param<std::string>("mode", mode, "exact");
    pnh.param<double>("height_offset", offset, 0.0);
    const uint32_t m = mode == "polar" ? GRIDCORE_MODE_POLAR : GRIDCORE_MODE_EXACT;
    if (mode != "exact" && mode != "polar") ROS_WARN("unknown ~mode '%s', using exact", mode.c_str());
    if (gridcore_mapper_new(m, static_cast<float>(offset), &mapper_) != GRIDCORE_STATUS_OK) {
      throw std::runtime_error("gridcore_mapper_new failed");
    }
    for (uint32_t l = 0; l < GRIDCORE_LAYERS; ++l) {
      grids_.push_back(nh.advertise<nav_msgs::OccupancyGrid>(prefix + "/" + kLayers[l], 1, true));
    }
    raw_ = nh.advertise<std_msgs::Float32MultiArray>(prefix + "/layers", 1, true);
    sub_ = nh.subscribe(input, 2, &Node::on_cloud, this);
    ROS_INFO("gridcore %s: %s -> %s/*, mode %s, height offset %.2f m", gridcore_version(), input.c_str(), prefix.c_str(),
             mode.c_str(), offset);
  }
  ~Node() { gridcore_mapper_free(mapper_); }
  Node(const Node &) = delete;
  Node &operator=(const Node &) = delete;

 private:
  void on_cloud(const sensor_msgs::PointCloud2ConstPtr &msg) {
    // Untrusted input: nothing of the cloud is read before every size and offset is checked.
    example::CloudLayout layout;
    if (const char *why = example::check_cloud(*msg, &layout)) {
      ++dropped_;
      ROS_ERROR_THROTTLE(5, "dropped cloud (frame '%s', %u x %u points, point_step %u, row_step %u, %zu bytes): %s; %zu dropped so far",
                         msg->header.frame_id.c_str(), msg->width, msg->height, msg->point_step, msg->row_step,
                         msg->data.size(), why, dropped_);
      return;
    }
    const uint8_t *points = msg->data.data();
    if (layout.padded_rows()) {
      // Rows with padding between them are not one strided block: copy the rows together into
      // a buffer kept from cloud to cloud (it grows to the largest cloud once).
      compact_.resize(layout.count * layout.point_step);
      for (size_t r = 0; r < layout.rows; ++r) {
        std::memcpy(compact_.data() + r * layout.row_bytes, msg->data.data() + r * layout.row_step, layout.row_bytes);
      }
      points = compact_.data();
    }
    gridcore_stats stats{};
    const gridcore_status s =
        gridcore_mapper_compute(mapper_, layout.count == 0 ? nullptr : points, layout.count, layout.point_step,
                                layout.offsets[0], layout.offsets[1], layout.offsets[2], layout.offsets[3], &stats);
    if (s != GRIDCORE_STATUS_OK) {
      char text[128];
      size_t n = 0;
      gridcore_status_message(s, text, sizeof text, &n);
      ROS_ERROR_THROTTLE(5, "gridcore: %s", text);
      return;
    }
    std_msgs::Float32MultiArray raw;
    raw.layout.dim.resize(3);
    raw.layout.dim[0].label = "layer";
    raw.layout.dim[0].size = GRIDCORE_LAYERS;
    raw.layout.dim[0].stride = GRIDCORE_LAYERS * GRIDCORE_CELLS;
    raw.layout.dim[1].label = "row";
    raw.layout.dim[1].size = GRIDCORE_ROWS;
    raw.layout.dim[1].stride = GRIDCORE_CELLS;
    raw.layout.dim[2].label = "col";
    raw.layout.dim[2].size = GRIDCORE_COLS;
    raw.layout.dim[2].stride = GRIDCORE_COLS;
    raw.data.resize(GRIDCORE_LAYERS * GRIDCORE_CELLS);
    size_t n = 0;
    gridcore_mapper_layers(mapper_, raw.data.data(), raw.data.size(), &n);

    for (uint32_t l = 0; l < GRIDCORE_LAYERS; ++l) {
      nav_msgs::OccupancyGrid g;
      g.header = msg->header;
      g.info.map_load_time = msg->header.stamp;
      g.info.resolution = 0.1f;
      g.info.width = GRIDCORE_COLS;
      g.info.height = GRIDCORE_ROWS;
      g.info.origin.position.x = -50.05;
      g.info.origin.position.y = -25.05;
      g.info.origin.orientation.w = 1.0;
      g.data.resize(GRIDCORE_CELLS);
      const float *layer = raw.data.data() + l * GRIDCORE_CELLS;
      for (size_t row = 0; row < GRIDCORE_ROWS; ++row) {
        const size_t og_row = GRIDCORE_ROWS - 1 - row;
        for (size_t col = 0; col < GRIDCORE_COLS; ++col) {
          g.data[og_row * GRIDCORE_COLS + col] = scale(l, layer[row * GRIDCORE_COLS + col]);
        }
      }
      grids_[l].publish(g);
    }
    raw_.publish(raw);
    ROS_DEBUG("grid from %zu points (%zu used)", stats.points, stats.used);
  }

  gridcore_mapper *mapper_ = nullptr;
  std::vector<uint8_t> compact_;
  size_t dropped_ = 0;
  std::vector<ros::Publisher> grids_;
  ros::Publisher raw_;
  ros::Subscriber sub_;
};

}  // namespace

int main(int argc, char **argv) {
  ros::init(argc, argv, "gridcore_node");
  ros::NodeHandle nh, pnh("~");
  try {
    Node node(nh, pnh);
    ros::spin();
  } catch (const std::exception &e) {
    ROS_FATAL("%s", e.what());
    return 1;
  }
  return 0;
}
