//! lbrgrasp-planner: analytic IK, MP-TrajOpt, pose filter, grasp task, language, daemon.
