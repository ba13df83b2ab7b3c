#include <cmath>
#include <cstdio>
#include <hdif/ros/goal_action.hpp>
#include <stdexcept>

namespace hdif {
namespace glue {

GoalActionTracker::GoalActionTracker(double stuck_timeout) : stuck_timeout_(stuck_timeout) {
  if (!(stuck_timeout >= 0.0) || !std::isfinite(stuck_timeout))
    throw std::invalid_argument("stuck timeout must be finite and >= 0");
}

void GoalActionTracker::start(uint64_t goal_version, double now) {
  active_ = true;
  goal_version_ = goal_version;
  stuck_outcome_ = StepOutcome::kDriving;
  stuck_since_ = now;
}

void GoalActionTracker::clear() {
  active_ = false;
  stuck_outcome_ = StepOutcome::kDriving;
}

ActionUpdate GoalActionTracker::update(StepOutcome outcome, const std::string& message, uint64_t step_goal_version,
                                       uint64_t current_goal_version, double now) {
  ActionUpdate u;
  if (!active_) return u;
  u.state = ActionState::kActive;
  if (current_goal_version != goal_version_) {
    clear();
    u.state = ActionState::kAborted;
    u.text = "replaced by a goal or waypoints on a topic";
    return u;
  }
  if (step_goal_version != goal_version_) return u;  // the step planned to an older goal
  switch (outcome) {
    case StepOutcome::kReached:
      clear();
      u.state = ActionState::kSucceeded;
      u.text = "goal reached";
      return u;
    case StepOutcome::kGoalRefused:
      clear();
      u.state = ActionState::kAborted;
      u.text = message;
      return u;
    case StepOutcome::kBlocked:
    case StepOutcome::kNoTransform: {
      // Time going backwards (a looping bag) restarts the count rather than aborting at once.
      if (stuck_outcome_ != outcome || now < stuck_since_) {
        stuck_outcome_ = outcome;
        stuck_since_ = now;
      }
      if (now - stuck_since_ >= stuck_timeout_) {
        char buf[64];
        std::snprintf(buf, sizeof(buf), " for %.1f s", now - stuck_since_);
        clear();
        u.state = ActionState::kAborted;
        u.text = message + buf;
      }
      return u;
    }
    case StepOutcome::kDriving:
    case StepOutcome::kOther:
      stuck_outcome_ = StepOutcome::kDriving;
      return u;
  }
  return u;
}

}  // namespace glue
}  // namespace hdif
