"""lattune's terminal app: tune a lateral MPC planner's weights from a drive log, keyboard only."""
