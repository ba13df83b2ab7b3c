// Relays hdif/GridMap through the C++ conversions: in `grid_map_in`, out `grid_map_out` with zero
// start indices plus layers `cell_x`, `cell_y` holding each cell centre as hdif::Grid computes it.
// It exists so a rostest can check that rospy and roscpp read the same message cell for cell.
#include <nodelet/nodelet.h>
#include <ros/ros.h>

#include <hdif/ros/grid_map_conversions.hpp>
#include <pluginlib/class_list_macros.hpp>

namespace hdif {

class GridMapRelayNodelet : public nodelet::Nodelet {
 private:
  void onInit() override {
    ros::NodeHandle& nh = getNodeHandle();
    pub_ = nh.advertise<hdif::GridMap>("grid_map_out", 2, true);
    sub_ = nh.subscribe("grid_map_in", 2, &GridMapRelayNodelet::callback, this);
  }

  void callback(const hdif::GridMap::ConstPtr& in) {
    try {
      Grid grid = fromMessage(*in);
      Grid::Layer& cx = grid.add("cell_x", 0.0f);
      Grid::Layer& cy = grid.add("cell_y", 0.0f);
      for (int c = 0; c < grid.cols(); ++c)
        for (int r = 0; r < grid.rows(); ++r) {
          const Eigen::Vector2d p = grid.position(r, c);
          cx(r, c) = static_cast<float>(p.x());
          cy(r, c) = static_cast<float>(p.y());
        }
      hdif::GridMapPtr out(new hdif::GridMap);
      toMessage(grid, *out, {}, in->basic_layers);
      out->info.header = in->info.header;
      pub_.publish(out);
    } catch (const MessageFormatError& e) {
      NODELET_ERROR_STREAM_THROTTLE(1.0, "GridMapRelay: dropping malformed GridMap: " << e.what());
    }
  }

  ros::Publisher pub_;
  ros::Subscriber sub_;
};

}  // namespace hdif

PLUGINLIB_EXPORT_CLASS(hdif::GridMapRelayNodelet, nodelet::Nodelet)
