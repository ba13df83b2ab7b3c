// The move_base action's state machine (glue::GoalActionTracker): no ROS master needed.
#include <gtest/gtest.h>

#include <cmath>
#include <hdif/ros/goal_action.hpp>
#include <stdexcept>

using hdif::glue::ActionState;
using hdif::glue::GoalActionTracker;
using hdif::glue::StepOutcome;

TEST(GoalActionTracker, IdleUntilStartedAndIgnoresEverything) {
  GoalActionTracker t(2.0);
  EXPECT_FALSE(t.active());
  EXPECT_EQ(t.update(StepOutcome::kReached, "goal reached", 0, 0, 1.0).state, ActionState::kIdle);
}

TEST(GoalActionTracker, SucceedsOnArrival) {
  GoalActionTracker t(2.0);
  t.start(3, 10.0);
  EXPECT_EQ(t.update(StepOutcome::kDriving, "driving", 3, 3, 10.1).state, ActionState::kActive);
  const auto u = t.update(StepOutcome::kReached, "goal reached", 3, 3, 12.0);
  EXPECT_EQ(u.state, ActionState::kSucceeded);
  EXPECT_EQ(u.text, "goal reached");
  EXPECT_FALSE(t.active());
  // Ended: later steps change nothing.
  EXPECT_EQ(t.update(StepOutcome::kReached, "goal reached", 3, 3, 12.1).state, ActionState::kIdle);
}

TEST(GoalActionTracker, AStepAboutAnOlderGoalSaysNothing) {
  GoalActionTracker t(0.0);
  t.start(5, 0.0);
  // The step began before the action's goal was set: its "goal reached" is the previous goal's.
  EXPECT_EQ(t.update(StepOutcome::kReached, "goal reached", 4, 5, 0.1).state, ActionState::kActive);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "blocked", 4, 5, 0.2).state, ActionState::kActive);
  EXPECT_TRUE(t.active());
}

TEST(GoalActionTracker, RefusedGoalAbortsAtOnceWithTheReason) {
  GoalActionTracker t(5.0);
  t.start(1, 0.0);
  const auto u = t.update(StepOutcome::kGoalRefused, "stopped: goal 0 is 2e+06 m away", 1, 1, 0.05);
  EXPECT_EQ(u.state, ActionState::kAborted);
  EXPECT_EQ(u.text, "stopped: goal 0 is 2e+06 m away");
}

TEST(GoalActionTracker, BlockedAbortsOnlyWhenSustained) {
  GoalActionTracker t(2.0);
  t.start(1, 0.0);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "stopped: blocked", 1, 1, 1.0).state, ActionState::kActive);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "stopped: blocked", 1, 1, 2.9).state, ActionState::kActive);
  const auto u = t.update(StepOutcome::kBlocked, "stopped: blocked", 1, 1, 3.0);
  EXPECT_EQ(u.state, ActionState::kAborted);
  EXPECT_EQ(u.text, "stopped: blocked for 2.0 s");
}

TEST(GoalActionTracker, ABlockThatClearsRestartsTheCount) {
  GoalActionTracker t(2.0);
  t.start(1, 0.0);
  t.update(StepOutcome::kBlocked, "b", 1, 1, 0.0);
  t.update(StepOutcome::kBlocked, "b", 1, 1, 1.9);
  EXPECT_EQ(t.update(StepOutcome::kDriving, "driving", 1, 1, 2.0).state, ActionState::kActive);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "b", 1, 1, 2.1).state, ActionState::kActive);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "b", 1, 1, 4.0).state, ActionState::kActive);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "b", 1, 1, 4.2).state, ActionState::kAborted);
}

TEST(GoalActionTracker, StaleInputIsNotTheGoalsFault) {
  GoalActionTracker t(1.0);
  t.start(1, 0.0);
  for (double now = 0.0; now < 10.0; now += 0.5)
    EXPECT_EQ(t.update(StepOutcome::kOther, "stopped: costmap is 1 s old", 1, 1, now).state, ActionState::kActive);
}

TEST(GoalActionTracker, MissingTransformAbortsWhenSustainedAndSwitchingReasonRestarts) {
  GoalActionTracker t(1.0);
  t.start(1, 0.0);
  t.update(StepOutcome::kNoTransform, "stopped: goal: no transform", 1, 1, 0.0);
  // From "no transform" to "blocked": a new kind of stuck, counted afresh.
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "b", 1, 1, 0.9).state, ActionState::kActive);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "b", 1, 1, 1.5).state, ActionState::kActive);
  const auto u = t.update(StepOutcome::kBlocked, "b", 1, 1, 2.0);
  EXPECT_EQ(u.state, ActionState::kAborted);
}

TEST(GoalActionTracker, TimeGoingBackwardsRestartsTheCount) {
  GoalActionTracker t(1.0);
  t.start(1, 100.0);
  t.update(StepOutcome::kBlocked, "b", 1, 1, 100.0);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "b", 1, 1, 5.0).state, ActionState::kActive);
  EXPECT_EQ(t.update(StepOutcome::kBlocked, "b", 1, 1, 6.0).state, ActionState::kAborted);
}

TEST(GoalActionTracker, ATopicGoalReplacingTheActionsAbortsIt) {
  GoalActionTracker t(1.0);
  t.start(7, 0.0);
  const auto u = t.update(StepOutcome::kDriving, "driving", 7, 8, 0.1);
  EXPECT_EQ(u.state, ActionState::kAborted);
  EXPECT_EQ(u.text, "replaced by a goal or waypoints on a topic");
  EXPECT_FALSE(t.active());
}

TEST(GoalActionTracker, ClearForgetsTheGoalAndStartRearms) {
  GoalActionTracker t(0.5);
  t.start(1, 0.0);
  t.clear();
  EXPECT_EQ(t.update(StepOutcome::kReached, "goal reached", 1, 1, 0.1).state, ActionState::kIdle);
  t.start(2, 1.0);
  EXPECT_EQ(t.goalVersion(), 2u);
  EXPECT_EQ(t.update(StepOutcome::kReached, "goal reached", 2, 2, 1.1).state, ActionState::kSucceeded);
}

TEST(GoalActionTracker, RejectsABadTimeout) {
  EXPECT_THROW(GoalActionTracker(-1.0), std::invalid_argument);
  EXPECT_THROW(GoalActionTracker(std::nan("")), std::invalid_argument);
}
