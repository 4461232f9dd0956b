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
//              ~debug/processing_time_ms (std_msgs/Float64, the whole callback), and
//              ~debug/check_time_ms, ~debug/layers_time_ms, ~debug/publish_time_ms per stage
//              (as Autoware nodes publish theirs).
// With ~model (a package built with GRIDCORE_FEATURES=infer) also:
//              <output_prefix>/semantic nav_msgs/OccupancyGrid of class ids 0-11 (rows flipped
//              as below), <output_prefix>/semantic_image sensor_msgs/Image rgb8, 1001 x 501,
//              image row 0 at +y (the vehicle's left; gridcore's row order), each class in its
//              SemanticKITTI colour, and ~debug/segment_time_ms.
// Parameters:  ~input_topic, ~output_prefix (default "grid"), ~mode ("exact" | "polar"),
//              ~height_offset (metres, default 0), ~threads (1-16, default 1: each cloud's
//              layers computed in that many parts on as many threads, the same layers); ~model (a contract-v1 or v2 .onnx, default none),
//              ~model_provider ("auto" | "cpu" | "cuda" | "tensorrt", default "auto"),
//              ~model_threads (ONNX Runtime threads, default 0: all cores), ~require_gpu
//              (default false: a GPU provider that cannot be used falls back to the CPU).
//
// OccupancyGrid scaling (value -> 0..100, -1 for no data): intensity 0..1 -> 0..100; heights
// -3..+3 m (after the height offset) -> 0..100; observability rays, capped at 100. The grid's
// origin is (-50.05, -25.05) m with 0.1 m cells, width 1001 (x), height 501 (y); OccupancyGrid
// rows start at -y, so the rows are flipped relative to gridcore's row-major storage.
#include <gridcore.h>
#include <nav_msgs/OccupancyGrid.h>
#include <ros/ros.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/PointCloud2.h>
#include <std_msgs/Float32MultiArray.h>
#include <std_msgs/Float64.h>

#include "cloud_check.hpp"

#include <chrono>
#include <algorithm>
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

#if defined(GRIDCORE_INFER)
// SemanticKITTI's colour (RGB) of each class's main SemanticKITTI class, as semgrid's PNGs.
const uint8_t kClassColours[12][3] = {{100, 150, 245}, {255, 30, 30},  {100, 230, 245}, {255, 40, 200},
                                      {255, 0, 255},   {75, 0, 75},    {175, 0, 75},    {255, 200, 0},
                                      {255, 120, 50},  {0, 175, 0},    {135, 60, 0},    {150, 240, 80}};

uint32_t provider_of(const std::string &name) {
  if (name == "cpu") return GRIDCORE_PROVIDER_CPU;
  if (name == "cuda") return GRIDCORE_PROVIDER_CUDA;
  if (name == "tensorrt") return GRIDCORE_PROVIDER_TENSORRT;
  if (name != "auto") ROS_WARN("unknown ~model_provider '%s', using auto", name.c_str());
  return GRIDCORE_PROVIDER_AUTO;
}
#endif

// Milliseconds since `t0`.
double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// The OccupancyGrid frame of the grid: 1001 x 501 cells of 0.1 m, origin at the grid's corner,
// stamped and framed as the cloud.
nav_msgs::OccupancyGrid grid_message(const std_msgs::Header &header) {
  nav_msgs::OccupancyGrid g;
  g.header = header;
  g.info.map_load_time = header.stamp;
  g.info.resolution = 0.1f;
  g.info.width = GRIDCORE_COLS;
  g.info.height = GRIDCORE_ROWS;
  g.info.origin.position.x = -50.05;
  g.info.origin.position.y = -25.05;
  g.info.origin.orientation.w = 1.0;
  g.data.resize(GRIDCORE_CELLS);
  return g;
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
    int threads = 1;
    pnh.param<int>("threads", threads, 1);
    if (threads < 1 || threads > 16) {
      ROS_WARN("~threads %d outside 1-16, using 1", threads);
      threads = 1;
    }
    threads_ = static_cast<uint32_t>(threads);
    const uint32_t m = mode == "polar" ? GRIDCORE_MODE_POLAR : GRIDCORE_MODE_EXACT;
    if (mode != "exact" && mode != "polar") ROS_WARN("unknown ~mode '%s', using exact", mode.c_str());
    if (gridcore_mapper_new(m, static_cast<float>(offset), &mapper_) != GRIDCORE_STATUS_OK) {
      throw std::runtime_error("gridcore_mapper_new failed");
    }
    for (uint32_t l = 0; l < GRIDCORE_LAYERS; ++l) {
      grids_.push_back(nh.advertise<nav_msgs::OccupancyGrid>(prefix + "/" + kLayers[l], 1, true));
    }
    raw_ = nh.advertise<std_msgs::Float32MultiArray>(prefix + "/layers", 1, true);
    for (const char *stage : {"processing", "check", "layers", "publish"}) {
      times_.push_back(pnh.advertise<std_msgs::Float64>(std::string("debug/") + stage + "_time_ms", 1));
    }
    std::string model;
    pnh.param<std::string>("model", model, "");
    if (!model.empty()) load_model(nh, pnh, model, prefix);
    sub_ = nh.subscribe(input, 2, &Node::on_cloud, this);
    ROS_INFO("gridcore %s: %s -> %s/*, mode %s, height offset %.2f m, %u thread(s)%s%s", gridcore_version(),
             input.c_str(), prefix.c_str(), mode.c_str(), offset, threads_, model.empty() ? "" : ", model ",
             model.c_str());
  }
  ~Node() {
#if defined(GRIDCORE_INFER)
    gridcore_segmenter_free(segmenter_);
#endif
    gridcore_mapper_free(mapper_);
  }
  Node(const Node &) = delete;
  Node &operator=(const Node &) = delete;

 private:
#if defined(GRIDCORE_INFER)
  void load_model(ros::NodeHandle &nh, ros::NodeHandle &pnh, const std::string &model, const std::string &prefix) {
    std::string provider;
    int threads = 0;
    bool require_gpu = false;
    pnh.param<std::string>("model_provider", provider, "auto");
    pnh.param<int>("model_threads", threads, 0);
    pnh.param<bool>("require_gpu", require_gpu, false);
    const gridcore_status s = gridcore_segmenter_new(
        model.c_str(), provider_of(provider), 0, static_cast<uint32_t>(std::max(0, threads)),
        require_gpu ? GRIDCORE_SEGMENTER_REQUIRE_GPU : 0, nullptr, &segmenter_);
    if (s != GRIDCORE_STATUS_OK) {
      char detail[1024];
      size_t n = 0;
      gridcore_last_error_message(detail, sizeof detail, &n);
      throw std::runtime_error("~model " + model + ": " + detail);
    }
    uint32_t used = 0;
    gridcore_segmenter_provider(segmenter_, &used);
    ROS_INFO("model %s on %s", model.c_str(), used == GRIDCORE_PROVIDER_CPU ? "the CPU" : "the GPU");
    classes_.resize(GRIDCORE_CELLS);
    semantic_ = nh.advertise<nav_msgs::OccupancyGrid>(prefix + "/semantic", 1, true);
    image_ = nh.advertise<sensor_msgs::Image>(prefix + "/semantic_image", 1, true);
    segment_time_ = pnh.advertise<std_msgs::Float64>("debug/segment_time_ms", 1);
  }

  // Predicts the grid of the mapper's last scan and publishes it; false (logged) on failure.
  bool segment(const std_msgs::Header &header) {
    const auto t0 = std::chrono::steady_clock::now();
    const gridcore_status s =
        gridcore_segmenter_segment(segmenter_, mapper_, classes_.data(), classes_.size(), nullptr, 0);
    if (s != GRIDCORE_STATUS_OK) {
      char detail[1024];
      size_t n = 0;
      gridcore_last_error_message(detail, sizeof detail, &n);
      ROS_ERROR_THROTTLE(5, "segmenter: %s", detail);
      return false;
    }
    std_msgs::Float64 t;
    t.data = ms_since(t0);
    segment_time_.publish(t);
    nav_msgs::OccupancyGrid g = grid_message(header);
    sensor_msgs::Image img;
    img.header = header;
    img.height = GRIDCORE_ROWS;
    img.width = GRIDCORE_COLS;
    img.encoding = "rgb8";
    img.is_bigendian = 0;
    img.step = 3 * GRIDCORE_COLS;
    img.data.resize(3 * GRIDCORE_CELLS);
    for (size_t row = 0; row < GRIDCORE_ROWS; ++row) {
      const size_t og_row = GRIDCORE_ROWS - 1 - row;
      for (size_t col = 0; col < GRIDCORE_COLS; ++col) {
        const uint8_t c = classes_[row * GRIDCORE_COLS + col];
        g.data[og_row * GRIDCORE_COLS + col] = static_cast<int8_t>(c);
        std::memcpy(&img.data[3 * (row * GRIDCORE_COLS + col)], kClassColours[c < 12 ? c : 0], 3);
      }
    }
    semantic_.publish(g);
    image_.publish(img);
    return true;
  }
#else
  void load_model(ros::NodeHandle &, ros::NodeHandle &, const std::string &model, const std::string &) {
    throw std::runtime_error("~model " + model +
                             ": this node's gridcore has no segmenter (package it with GRIDCORE_FEATURES=infer)");
  }
#endif

  void publish_time(size_t stage, double ms) {
    std_msgs::Float64 t;
    t.data = ms;
    times_[stage].publish(t);
  }

  void on_cloud(const sensor_msgs::PointCloud2ConstPtr &msg) {
    const auto start = std::chrono::steady_clock::now();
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
    publish_time(1, ms_since(start));
    const auto layers_start = std::chrono::steady_clock::now();
    gridcore_stats stats{};
    const uint8_t *data = layout.count == 0 ? nullptr : points;
    const gridcore_status s =
        threads_ > 1 ? gridcore_mapper_compute_parallel(mapper_, data, layout.count, layout.point_step, layout.offsets[0],
                                                        layout.offsets[1], layout.offsets[2], layout.offsets[3], threads_,
                                                        &stats)
                     : gridcore_mapper_compute(mapper_, data, layout.count, layout.point_step, layout.offsets[0],
                                               layout.offsets[1], layout.offsets[2], layout.offsets[3], &stats);
    if (s != GRIDCORE_STATUS_OK) {
      char text[128];
      size_t n = 0;
      gridcore_status_message(s, text, sizeof text, &n);
      ROS_ERROR_THROTTLE(5, "gridcore: %s", text);
      return;
    }
    publish_time(2, ms_since(layers_start));
#if defined(GRIDCORE_INFER)
    if (segmenter_ != nullptr && !segment(msg->header)) return;
#endif
    const auto publish_start = std::chrono::steady_clock::now();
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
      nav_msgs::OccupancyGrid g = grid_message(msg->header);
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
    publish_time(3, ms_since(publish_start));
    publish_time(0, ms_since(start));
    ROS_DEBUG("grid from %zu points (%zu used)", stats.points, stats.used);
  }

  gridcore_mapper *mapper_ = nullptr;
  uint32_t threads_ = 1;
#if defined(GRIDCORE_INFER)
  gridcore_segmenter *segmenter_ = nullptr;
  std::vector<uint8_t> classes_;
  ros::Publisher semantic_, image_, segment_time_;
#endif
  std::vector<ros::Publisher> times_;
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
