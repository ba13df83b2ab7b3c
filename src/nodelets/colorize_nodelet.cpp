// hdif/ColorizeCloud: a raw lidar cloud (x, y, z, any other fields) plus N cameras -> the x, y, z,
// rgb cloud costmap_node reads. See docs/colorize.md for parameters, frames and diagnostics.
//
// Each camera namespace in ~cameras gives `<ns>/image_raw` (sensor_msgs/Image, any encoding
// cv_bridge turns into rgb8) and `<ns>/camera_info`, paired by exact stamp in a small bounded buffer.
// A cloud takes, per camera, the image nearest its stamp within ~stamp_tolerance, waiting at most
// ~image_wait wall seconds for one to arrive. Images and CameraInfos come in on the nodelet's own
// callback queue, served by its own thread: a cloud waiting on the nodelet manager's worker threads
// (a manager may have only one) never holds up the very images it waits for. Points go from the
// cloud frame at the cloud's stamp to the camera's optical frame at the image's stamp through
// ~fixed_frame (the vehicle moves between the two stamps), each lookup waiting at most ~tf_timeout.
// With ~motion_compensation (off by default) the points are first re-expressed in the lidar frame at
// the cloud's stamp from their per-point times and the odometry (include/hdif/motion_compensation.hpp).
#include <cv_bridge/cv_bridge.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <nav_msgs/Odometry.h>
#include <nodelet/nodelet.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/PointCloud2.h>
#include <sensor_msgs/image_encodings.h>
#include <tf2_eigen/tf2_eigen.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>

#include <chrono>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <pluginlib/class_list_macros.hpp>
#include <string>
#include <vector>

#include "hdif/colorize.hpp"
#include "hdif/motion_compensation.hpp"
#include "hdif/quaternion.hpp"
#include "hdif/ros/point_times.hpp"

namespace hdif {

namespace {

// One camera's inputs and counters.
struct CameraInput {
  std::string ns;
  ros::Subscriber image_sub, info_sub;
  std::deque<sensor_msgs::ImageConstPtr> images;      // waiting for their CameraInfo
  std::deque<sensor_msgs::CameraInfoConstPtr> infos;  // waiting for their image
  // Paired (image, camera) by stamp, oldest first, at most kBuffer.
  struct Frame {
    ros::Time stamp;
    std::string frame_id;
    PinholeCamera camera;
    cv_bridge::CvImageConstPtr rgb;
  };
  std::deque<Frame> frames;
  std::size_t matched = 0, stale = 0, rejected = 0, tf_failures = 0;
  std::string last_problem;
};

constexpr std::size_t kBuffer = 8;

// One odometry message: the pose of `child_frame` in the odometry's frame at `stamp`.
struct OdomSample {
  ros::Time stamp;
  std::string child_frame;
  Eigen::Isometry3d pose;
};

PinholeCamera cameraFromInfo(const sensor_msgs::CameraInfo& info) {
  const std::string& model = info.distortion_model;
  std::array<double, 5> d{0, 0, 0, 0, 0};
  if (model == "plumb_bob" || model == "rational_polynomial" || (model.empty() && info.D.empty())) {
    for (std::size_t i = 0; i < std::min<std::size_t>(5, info.D.size()); ++i) d[i] = info.D[i];
    for (std::size_t i = 5; i < info.D.size(); ++i)
      if (info.D[i] != 0.0)
        throw std::invalid_argument("camera_info: rational_polynomial with k4..k6 != 0 is not supported");
  } else {
    throw std::invalid_argument("camera_info: distortion model '" + model + "' is not supported (plumb_bob)");
  }
  if (info.binning_x > 1 || info.binning_y > 1 || (info.roi.width > 0 && info.roi.width != info.width))
    throw std::invalid_argument("camera_info: binning and ROI are not supported");
  return PinholeCamera(static_cast<int>(info.width), static_cast<int>(info.height), info.K[0], info.K[4], info.K[2],
                       info.K[5], d);
}

}  // namespace

class ColorizeCloudNodelet : public nodelet::Nodelet {
 public:
  ~ColorizeCloudNodelet() override {
    // No image callback may run on a half-destroyed nodelet: stop their subscriptions and thread first.
    odom_sub_.shutdown();
    for (auto& c : cameras_) {
      c->image_sub.shutdown();
      c->info_sub.shutdown();
    }
    if (image_spinner_) image_spinner_->stop();
  }

 private:
  void onInit() override {
    ros::NodeHandle& nh = getMTNodeHandle();
    ros::NodeHandle& pnh = getPrivateNodeHandle();
    std::vector<std::string> namespaces{"camera"};
    if (pnh.hasParam("cameras") && !pnh.getParam("cameras", namespaces)) {
      NODELET_ERROR("ColorizeCloud: ~cameras must be a list of namespaces, e.g. [front, left]; using [camera]");
      namespaces = {"camera"};
    }
    if (namespaces.empty()) NODELET_ERROR("ColorizeCloud: ~cameras is empty: every point will be out of view");
    fixed_frame_ = pnh.param<std::string>("fixed_frame", "odom");
    tolerance_ = pnh.param("stamp_tolerance", 0.05);
    image_wait_ = pnh.param("image_wait", 0.2);
    tf_timeout_ = pnh.param("tf_timeout", 0.1);
    const std::string out_of_view = pnh.param<std::string>("out_of_view", "drop");
    if (out_of_view != "drop" && out_of_view != "nan") {
      NODELET_ERROR_STREAM("ColorizeCloud: ~out_of_view must be 'drop' or 'nan', got '" << out_of_view
                                                                                        << "'; using drop");
    }
    keep_uncoloured_ = out_of_view == "nan";
    colorizer_ = colorizerFromParams(pnh);
    motion_compensation_ = pnh.param("motion_compensation", false);
    odom_topic_ = pnh.param<std::string>("odom_topic", "odom");
    const int odom_buffer = pnh.param("odom_buffer", 400);
    if (odom_buffer < 2) {
      NODELET_ERROR_STREAM("ColorizeCloud: ~odom_buffer must be at least 2, got " << odom_buffer << "; using 400");
    } else {
      odom_buffer_ = static_cast<std::size_t>(odom_buffer);
    }
    tf_listener_ = std::make_unique<tf2_ros::TransformListener>(tf_buffer_, nh, true);
    if (motion_compensation_) {
      // On the images' queue: odometry keeps arriving while a cloud waits for its images.
      ros::SubscribeOptions odom_opts = ros::SubscribeOptions::create<nav_msgs::Odometry>(
          odom_topic_, 50, [this](const nav_msgs::OdometryConstPtr& m) { onOdom(m); }, ros::VoidPtr(), &image_queue_);
      odom_sub_ = getNodeHandle().subscribe(odom_opts);
    }
    for (const std::string& ns : namespaces) {
      auto cam = std::make_unique<CameraInput>();
      cam->ns = ns;
      CameraInput* raw = cam.get();
      ros::SubscribeOptions image_opts = ros::SubscribeOptions::create<sensor_msgs::Image>(
          ros::names::append(ns, "image_raw"), 4, [this, raw](const sensor_msgs::ImageConstPtr& m) { onImage(raw, m); },
          ros::VoidPtr(), &image_queue_);
      cam->image_sub = nh.subscribe(image_opts);
      ros::SubscribeOptions info_opts = ros::SubscribeOptions::create<sensor_msgs::CameraInfo>(
          ros::names::append(ns, "camera_info"), 4,
          [this, raw](const sensor_msgs::CameraInfoConstPtr& m) { onInfo(raw, m); }, ros::VoidPtr(), &image_queue_);
      cam->info_sub = nh.subscribe(info_opts);
      cameras_.push_back(std::move(cam));
    }
    image_spinner_ = std::make_unique<ros::AsyncSpinner>(1, &image_queue_);
    image_spinner_->start();
    pub_ = nh.advertise<sensor_msgs::PointCloud2>("points", 2);
    // Clouds on the nodelet's single-threaded queue (one at a time: the colouriser keeps scratch
    // buffers); images on image_queue_ above, so a cloud can wait for its images.
    cloud_sub_ = getNodeHandle().subscribe("points_raw", 2, &ColorizeCloudNodelet::onCloud, this);
    diagnostics_ = std::make_unique<diagnostic_updater::Updater>(getNodeHandle(), pnh, getName());
    diagnostics_->setHardwareID("colorize");
    diagnostics_->add("Colorize cloud", this, &ColorizeCloudNodelet::diagnose);
    diag_timer_ =
        nh.createWallTimer(ros::WallDuration(1.0), [this](const ros::WallTimerEvent&) { diagnostics_->update(); });
  }

  // The colouriser from the ~occlusion* and ~min_depth parameters; a refused setting is logged and
  // the defaults are used.
  std::unique_ptr<Colorizer> colorizerFromParams(ros::NodeHandle& pnh) {
    ColorizeConfig c;
    c.occlusion = pnh.param("occlusion", true);
    c.cell_px = pnh.param("occlusion_cell_px", c.cell_px);
    c.point_radius_m = pnh.param("occlusion_point_radius", c.point_radius_m);
    c.max_splat_px = pnh.param("occlusion_max_splat_px", c.max_splat_px);
    c.margin_m = pnh.param("occlusion_margin", c.margin_m);
    c.margin_ratio = pnh.param("occlusion_margin_ratio", c.margin_ratio);
    c.min_depth_m = pnh.param("min_depth", c.min_depth_m);
    const std::string splat = pnh.param<std::string>("occlusion_splat", occlusionSplatName(c.splat));
    if (!parseOcclusionSplat(splat, &c.splat))
      NODELET_ERROR_STREAM("ColorizeCloud: ~occlusion_splat must be 'flat' or 'sloped', got '" << splat
                                                                                               << "'; using flat");
    c.sloped_margin_m = pnh.param("occlusion_sloped_margin", c.sloped_margin_m);
    c.sloped_margin_ratio = pnh.param("occlusion_sloped_margin_ratio", c.sloped_margin_ratio);
    c.slope_search_px = pnh.param("occlusion_slope_search_px", c.slope_search_px);
    try {
      return std::make_unique<Colorizer>(c);
    } catch (const std::invalid_argument& e) {
      NODELET_ERROR_STREAM("ColorizeCloud: " << e.what() << "; using the defaults");
      return std::make_unique<Colorizer>();
    }
  }

  // ---------------------------------------------------------------------------------------------
  // Cameras: pair each image with the CameraInfo of the same stamp.

  void onImage(CameraInput* cam, const sensor_msgs::ImageConstPtr& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    cam->images.push_back(m);
    if (cam->images.size() > kBuffer) cam->images.pop_front();
    pair(cam);
  }

  void onInfo(CameraInput* cam, const sensor_msgs::CameraInfoConstPtr& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    cam->infos.push_back(m);
    if (cam->infos.size() > kBuffer) cam->infos.pop_front();
    pair(cam);
  }

  void pair(CameraInput* cam) {  // mutex_ held
    bool added = false;
    for (auto it = cam->images.begin(); it != cam->images.end();) {
      const sensor_msgs::ImageConstPtr& img = *it;
      auto info = std::find_if(cam->infos.begin(), cam->infos.end(), [&](const sensor_msgs::CameraInfoConstPtr& i) {
        return i->header.stamp == img->header.stamp;
      });
      if (info == cam->infos.end()) {
        ++it;
        continue;
      }
      try {
        CameraInput::Frame f;
        f.stamp = img->header.stamp;
        f.frame_id = img->header.frame_id.empty() ? (*info)->header.frame_id : img->header.frame_id;
        f.camera = cameraFromInfo(**info);
        if (static_cast<int>(img->width) != f.camera.width() || static_cast<int>(img->height) != f.camera.height())
          throw std::invalid_argument("image is " + std::to_string(img->width) + " x " + std::to_string(img->height) +
                                      ", camera_info says " + std::to_string(f.camera.width()) + " x " +
                                      std::to_string(f.camera.height()));
        f.rgb = cv_bridge::toCvShare(img, sensor_msgs::image_encodings::RGB8);
        cam->frames.push_back(std::move(f));
        if (cam->frames.size() > kBuffer) cam->frames.pop_front();
        added = true;
      } catch (const std::exception& e) {  // std::invalid_argument, cv_bridge::Exception, cv::Exception
        ++cam->rejected;
        cam->last_problem = e.what();
        NODELET_WARN_STREAM_THROTTLE(5.0, "ColorizeCloud: dropping image from " << cam->ns << ": " << e.what());
      }
      cam->infos.erase(info);
      it = cam->images.erase(it);
    }
    if (added) images_cv_.notify_all();
  }

  // The frame nearest `stamp` within the tolerance, or none (mutex_ held).
  const CameraInput::Frame* match(const CameraInput& cam, const ros::Time& stamp) const {
    const CameraInput::Frame* best = nullptr;
    double best_dt = tolerance_;
    for (const auto& f : cam.frames) {
      const double dt = std::abs((f.stamp - stamp).toSec());
      if (dt <= best_dt) {
        best = &f;
        best_dt = dt;
      }
    }
    return best;
  }

  // True when this camera's frame for `stamp` is known: matched, or a newer image than the stamp
  // plus tolerance arrived (so none will) (mutex_ held).
  bool settled(const CameraInput& cam, const ros::Time& stamp) const {
    if (match(cam, stamp)) return true;
    return !cam.frames.empty() && (cam.frames.back().stamp - stamp).toSec() > tolerance_;
  }

  // ---------------------------------------------------------------------------------------------
  // Odometry: a bounded history of poses, strictly increasing in time.

  void onOdom(const nav_msgs::OdometryConstPtr& m) {
    const geometry_msgs::Pose& p = m->pose.pose;
    const UnitQuaternion q = unitQuaternion(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w);
    std::lock_guard<std::mutex> lock(mutex_);
    if (!q.valid || !std::isfinite(p.position.x) || !std::isfinite(p.position.y) || !std::isfinite(p.position.z)) {
      ++odom_rejected_;
      last_compensation_problem_ = "odometry with a non-finite position or an invalid quaternion";
      return;
    }
    if (!odom_.empty() && m->header.stamp <= odom_.back().stamp) {
      if (m->header.stamp == odom_.back().stamp) {
        ++odom_rejected_;
        last_compensation_problem_ = "odometry with a repeated stamp";
        return;
      }
      odom_.clear();  // time went back (a bag looped, a simulation restarted): the old poses are another run's
    }
    OdomSample s;
    s.stamp = m->header.stamp;
    s.child_frame = m->child_frame_id;
    s.pose = Eigen::Translation3d(p.position.x, p.position.y, p.position.z) * Eigen::Quaterniond(q.w, q.x, q.y, q.z);
    odom_.push_back(std::move(s));
    if (odom_.size() > odom_buffer_) odom_.pop_front();
  }

  // Re-expresses the points in the cloud frame at its stamp (~motion_compensation). A cloud without
  // per-point times, odometry or the lidar's extrinsic is left as it is and counted.
  void compensate(const sensor_msgs::PointCloud2& m, std::vector<float>* xyz) {
    std::vector<float> times;
    std::string why;
    if (!glue::readPointTimes(m, &times, &why)) {
      std::lock_guard<std::mutex> lock(mutex_);
      ++clouds_without_time_;
      last_compensated_ = false;
      last_compensation_problem_ = why;
      return;
    }
    std::vector<OdomSample> history;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      history.assign(odom_.begin(), odom_.end());
    }
    auto fail = [&](const std::string& problem) {
      std::lock_guard<std::mutex> lock(mutex_);
      ++clouds_not_compensated_;
      last_compensated_ = false;
      last_compensation_problem_ = problem;
      NODELET_WARN_STREAM_THROTTLE(5.0, "ColorizeCloud: cloud not motion-compensated: " << problem);
    };
    if (history.empty()) return fail("no odometry on " + odom_sub_.getTopic() + " yet");
    // The lidar's pose on the odometry's body (static: the latest transform).
    Eigen::Isometry3d extrinsic = Eigen::Isometry3d::Identity();
    const std::string& body = history.back().child_frame;
    if (!body.empty() && body != m.header.frame_id) {
      try {
        extrinsic = tf2::transformToEigen(
            tf_buffer_.lookupTransform(body, m.header.frame_id, ros::Time(0), ros::Duration(tf_timeout_)));
      } catch (const tf2::TransformException& e) {
        return fail("tf " + body + " <- " + m.header.frame_id + ": " + e.what());
      }
    }
    std::vector<SensorPose> poses(history.size());
    for (std::size_t k = 0; k < history.size(); ++k) {
      const Eigen::Isometry3d T = history[k].pose * extrinsic;
      poses[k].t = (history[k].stamp - m.header.stamp).toSec();
      poses[k].position = T.translation();
      poses[k].orientation = Eigen::Quaterniond(T.linear());
    }
    MotionCompensationStats st;
    try {
      st = compensateMotion(std::move(poses), 0.0, times.data(), xyz->data(), times.size());
    } catch (const std::invalid_argument& e) {
      return fail(e.what());
    }
    std::lock_guard<std::mutex> lock(mutex_);
    ++clouds_compensated_;
    last_compensated_ = true;
    points_time_dropped_ += st.dropped;
    points_clamped_ += st.clamped;
    if (st.reference_clamped) ++clouds_stamp_outside_odometry_;
  }

  // ---------------------------------------------------------------------------------------------
  // Clouds

  void onCloud(const sensor_msgs::PointCloud2ConstPtr& msg) {
    const ros::Time stamp = msg->header.stamp;
    std::vector<float> xyz;
    std::string problem;
    if (!readXyz(*msg, &xyz, &problem)) {
      std::lock_guard<std::mutex> lock(mutex_);
      ++clouds_rejected_;
      last_problem_ = problem;
      NODELET_WARN_STREAM_THROTTLE(5.0, "ColorizeCloud: dropping malformed cloud: " << problem);
      return;
    }
    const std::size_t n = xyz.size() / 3;
    std::vector<CameraFrame> frames;
    std::vector<cv_bridge::CvImageConstPtr> keep_alive;
    std::vector<PendingTf> pending;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(image_wait_);
      images_cv_.wait_until(lock, deadline, [&] {
        for (const auto& c : cameras_)
          if (!settled(*c, stamp)) return false;
        return true;
      });
      for (auto& c : cameras_) {
        const CameraInput::Frame* f = match(*c, stamp);
        if (!f) {
          ++c->stale;
          c->last_problem =
              "no image within " + std::to_string(tolerance_) + " s of the cloud at " + std::to_string(stamp.toSec());
          continue;
        }
        ++c->matched;
        CameraFrame cf;
        cf.camera = f->camera;
        cf.image = {f->rgb->image.data, f->rgb->image.cols, f->rgb->image.rows, static_cast<int>(f->rgb->image.step)};
        keep_alive.push_back(f->rgb);  // the image outlives its buffer slot while we use it
        frames.push_back(cf);
        pending.push_back({f->frame_id, f->stamp, c.get()});
      }
    }
    // After the image wait: the odometry covering the scan's end has had that long to arrive.
    if (motion_compensation_) compensate(*msg, &xyz);
    // tf per matched camera (outside the lock: lookups wait).
    std::vector<CameraFrame> usable;
    for (std::size_t k = 0; k < frames.size(); ++k) {
      const PendingTf& p = pending[k];
      try {
        const geometry_msgs::TransformStamped t = tf_buffer_.lookupTransform(
            p.frame_id, p.stamp, msg->header.frame_id, stamp, fixed_frame_, ros::Duration(tf_timeout_));
        frames[k].cloud_to_optical = tf2::transformToEigen(t).cast<float>();
        usable.push_back(frames[k]);
      } catch (const tf2::TransformException& e) {
        std::lock_guard<std::mutex> lock(mutex_);
        ++p.camera->tf_failures;
        p.camera->last_problem = std::string("tf: ") + e.what();
        NODELET_WARN_STREAM_THROTTLE(5.0, "ColorizeCloud: no transform "
                                              << p.frame_id << " <- "
                                              << (msg->header.frame_id.empty() ? "<empty frame>" : msg->header.frame_id)
                                              << " via " << fixed_frame_ << ": " << e.what());
      }
    }
    std::vector<std::uint8_t> rgb(3 * n, 0);
    std::vector<PointColour> state(n);
    const ColorizeStats st = colorizer_->colorize(xyz.data(), n, 3, usable, rgb.data(), state.data());
    pub_.publish(buildCloud(*msg, xyz, rgb, state, st));
    std::lock_guard<std::mutex> lock(mutex_);
    ++clouds_;
    totals_.points += st.points;
    totals_.coloured += st.coloured;
    totals_.out_of_view += st.out_of_view;
    totals_.occluded += st.occluded;
    totals_.invalid += st.invalid;
    last_ = st;
    last_cameras_used_ = usable.size();
  }

  // x, y, z of every point as contiguous floats; false (and why) for a cloud that cannot be read.
  static bool readXyz(const sensor_msgs::PointCloud2& m, std::vector<float>* xyz, std::string* problem) {
    int off[3] = {-1, -1, -1};
    const char* names[3] = {"x", "y", "z"};
    for (const auto& f : m.fields)
      for (int k = 0; k < 3; ++k)
        if (f.name == names[k]) {
          if (f.datatype != sensor_msgs::PointField::FLOAT32) {
            *problem = "field '" + f.name + "' is not float32";
            return false;
          }
          off[k] = static_cast<int>(f.offset);
        }
    for (int k = 0; k < 3; ++k)
      if (off[k] < 0) {
        *problem = std::string("no field '") + names[k] + "'";
        return false;
      }
    if (m.is_bigendian) {
      *problem = "big-endian clouds are not supported";
      return false;
    }
    const std::size_t n = static_cast<std::size_t>(m.width) * m.height;
    if (n && (m.row_step < m.width * m.point_step || m.data.size() < static_cast<std::size_t>(m.row_step) * m.height)) {
      *problem = "data size " + std::to_string(m.data.size()) + " disagrees with row_step " +
                 std::to_string(m.row_step) + " x height " + std::to_string(m.height);
      return false;
    }
    for (int k = 0; k < 3; ++k)
      if (off[k] + 4 > static_cast<int>(m.point_step)) {
        *problem = "field offsets overrun point_step";
        return false;
      }
    xyz->resize(3 * n);
    std::size_t i = 0;
    for (std::uint32_t r = 0; r < m.height; ++r)
      for (std::uint32_t c = 0; c < m.width; ++c, ++i) {
        const std::uint8_t* p = m.data.data() + static_cast<std::size_t>(r) * m.row_step + c * m.point_step;
        for (int k = 0; k < 3; ++k) std::memcpy(&(*xyz)[3 * i + k], p + off[k], 4);
      }
    return true;
  }

  // x, y, z, rgb (PCL packed float32, 0x00RRGGBB), as the simulator's coloured cloud. Points
  // without colour are dropped, or (~out_of_view: nan) kept with rgb NaN.
  sensor_msgs::PointCloud2Ptr buildCloud(const sensor_msgs::PointCloud2& in, const std::vector<float>& xyz,
                                         const std::vector<std::uint8_t>& rgb, const std::vector<PointColour>& state,
                                         const ColorizeStats& st) const {
    sensor_msgs::PointCloud2Ptr out(new sensor_msgs::PointCloud2);
    out->header = in.header;
    out->height = 1;
    out->fields.resize(4);
    const char* names[4] = {"x", "y", "z", "rgb"};
    for (int k = 0; k < 4; ++k) {
      out->fields[k].name = names[k];
      out->fields[k].offset = 4 * k;
      out->fields[k].datatype = sensor_msgs::PointField::FLOAT32;
      out->fields[k].count = 1;
    }
    out->is_bigendian = false;
    out->point_step = 16;
    const std::size_t n = state.size();
    const std::size_t kept = keep_uncoloured_ ? n - st.invalid : st.coloured;
    out->width = static_cast<std::uint32_t>(kept);
    out->row_step = 16 * out->width;
    out->data.resize(16 * kept);
    out->is_dense = true;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::uint8_t* dst = out->data.data();
    for (std::size_t i = 0; i < n; ++i) {
      if (state[i] == PointColour::kInvalid) continue;
      const bool coloured = state[i] == PointColour::kColoured;
      if (!coloured && !keep_uncoloured_) continue;
      std::memcpy(dst, &xyz[3 * i], 12);
      if (coloured) {
        const std::uint32_t packed = (static_cast<std::uint32_t>(rgb[3 * i]) << 16) |
                                     (static_cast<std::uint32_t>(rgb[3 * i + 1]) << 8) | rgb[3 * i + 2];
        std::memcpy(dst + 12, &packed, 4);
      } else {
        std::memcpy(dst + 12, &nan, 4);
      }
      dst += 16;
    }
    return out;
  }

  // ---------------------------------------------------------------------------------------------
  // Diagnostics

  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat) {
    std::lock_guard<std::mutex> lock(mutex_);
    using diagnostic_msgs::DiagnosticStatus;
    std::size_t stale = 0, tf_fail = 0;
    for (const auto& c : cameras_) {
      stale += c->stale;
      tf_fail += c->tf_failures;
    }
    if (clouds_ == 0)
      stat.summary(DiagnosticStatus::WARN, "no cloud yet on points_raw");
    else if (last_cameras_used_ < cameras_.size())
      stat.summary(DiagnosticStatus::WARN, "last cloud coloured by " + std::to_string(last_cameras_used_) + " of " +
                                               std::to_string(cameras_.size()) + " cameras (stale image or tf)");
    else if (motion_compensation_ && !last_compensated_)
      stat.summary(DiagnosticStatus::WARN, "last cloud not motion-compensated: " + last_compensation_problem_);
    else
      stat.summary(DiagnosticStatus::OK, "colourising");
    stat.add("clouds", clouds_);
    stat.add("clouds rejected (malformed)", clouds_rejected_);
    if (!last_problem_.empty()) stat.add("last malformed cloud", last_problem_);
    stat.add("points", totals_.points);
    stat.add("points coloured", totals_.coloured);
    stat.add("points out of view", totals_.out_of_view);
    stat.add("points occluded", totals_.occluded);
    stat.add("points invalid (NaN)", totals_.invalid);
    stat.add("last cloud: coloured / points", std::to_string(last_.coloured) + " / " + std::to_string(last_.points));
    if (motion_compensation_) {
      stat.add("clouds motion-compensated", clouds_compensated_);
      stat.add("clouds without a time field", clouds_without_time_);
      stat.add("clouds not compensated (odometry, tf)", clouds_not_compensated_);
      stat.add("clouds stamped outside the odometry", clouds_stamp_outside_odometry_);
      stat.add("points dropped (non-finite time)", points_time_dropped_);
      stat.add("points clamped (time outside the odometry)", points_clamped_);
      stat.add("odometry messages rejected", odom_rejected_);
      stat.add("odometry buffered", odom_.size());
      if (!last_compensation_problem_.empty()) stat.add("last compensation problem", last_compensation_problem_);
    }
    for (const auto& c : cameras_) {
      stat.add(c->ns + ": images matched", c->matched);
      stat.add(c->ns + ": stale (no image within tolerance)", c->stale);
      stat.add(c->ns + ": tf failures", c->tf_failures);
      stat.add(c->ns + ": images rejected", c->rejected);
      if (!c->last_problem.empty()) stat.add(c->ns + ": last problem", c->last_problem);
    }
  }

  struct PendingTf {
    std::string frame_id;
    ros::Time stamp;
    CameraInput* camera;
  };

  std::string fixed_frame_;
  double tolerance_ = 0.05, image_wait_ = 0.2, tf_timeout_ = 0.1;
  bool keep_uncoloured_ = false;
  bool motion_compensation_ = false;
  std::string odom_topic_;
  std::size_t odom_buffer_ = 400;
  ros::Subscriber odom_sub_;
  std::deque<OdomSample> odom_;  // oldest first, strictly increasing stamps (mutex_)
  std::size_t clouds_compensated_ = 0, clouds_without_time_ = 0, clouds_not_compensated_ = 0;
  std::size_t clouds_stamp_outside_odometry_ = 0, points_time_dropped_ = 0, points_clamped_ = 0, odom_rejected_ = 0;
  bool last_compensated_ = true;
  std::string last_compensation_problem_;
  std::unique_ptr<Colorizer> colorizer_;
  std::vector<std::unique_ptr<CameraInput>> cameras_;
  ros::CallbackQueue image_queue_;  // images and CameraInfos of every camera
  std::unique_ptr<ros::AsyncSpinner> image_spinner_;
  ros::Subscriber cloud_sub_;
  ros::Publisher pub_;
  tf2_ros::Buffer tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<diagnostic_updater::Updater> diagnostics_;
  ros::WallTimer diag_timer_;
  std::mutex mutex_;
  std::condition_variable images_cv_;
  std::size_t clouds_ = 0, clouds_rejected_ = 0, last_cameras_used_ = 0;
  ColorizeStats totals_, last_;
  std::string last_problem_;
};

}  // namespace hdif

PLUGINLIB_EXPORT_CLASS(hdif::ColorizeCloudNodelet, nodelet::Nodelet)
