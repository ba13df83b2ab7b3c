// The move_base action's bookkeeping for the MPPI nodelet, without ROS: which control-step verdicts
// end the active action goal, and how. The nodelet owns the actionlib server and calls update()
// after every control step; the rules (succeed on arrival, abort on a refused goal or on a
// sustained block, abort when a topic goal replaces the action's) live here so a gtest pins them.
#pragma once

#include <cstdint>
#include <string>

namespace hdif {
namespace glue {

// What one control step concluded about the goal it planned to.
enum class StepOutcome {
  kDriving,      // a command was sent
  kReached,      // the planner's goal-reached status (latched)
  kBlocked,      // every rollout entered a lethal cell
  kGoalRefused,  // the goal itself is unusable: not finite, empty frame, beyond kMaxGoalDistance
  kNoTransform,  // no tf from the goal's frame to the planning frame (yet)
  kOther,        // stopped for a reason that is not the goal's (stale input, bad costmap, ...)
};

enum class ActionState { kIdle, kActive, kSucceeded, kAborted };

struct ActionUpdate {
  ActionState state = ActionState::kIdle;  // kSucceeded / kAborted: end the goal now, with `text`
  std::string text;
};

class GoalActionTracker {
 public:
  // `stuck_timeout`: seconds a block (or a missing transform) must last before the goal is
  // aborted; a block that clears earlier is a detour being found, not a failure. Must be >= 0.
  explicit GoalActionTracker(double stuck_timeout);

  // An action goal was accepted and became the controller's goal number `goal_version`.
  void start(uint64_t goal_version, double now);
  // The action goal ended outside update() (cancelled, preempted, refused): forget it.
  void clear();
  bool active() const { return active_; }
  uint64_t goalVersion() const { return goal_version_; }

  // One control step's verdict. `step_goal_version` is the goal the step planned to (a step that
  // started before the action's goal was set says nothing about it); `current_goal_version` is the
  // controller's goal now (another one means a goal topic replaced the action's). `message` is
  // the step's diagnostic, used as the abort text. Times in seconds of one clock (ROS time).
  ActionUpdate update(StepOutcome outcome, const std::string& message, uint64_t step_goal_version,
                      uint64_t current_goal_version, double now);

 private:
  double stuck_timeout_;
  bool active_ = false;
  uint64_t goal_version_ = 0;
  StepOutcome stuck_outcome_ = StepOutcome::kDriving;  // kBlocked / kNoTransform while stuck
  double stuck_since_ = 0.0;
};

}  // namespace glue
}  // namespace hdif
