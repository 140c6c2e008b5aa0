//! lbrgrasp-hil: mock FRI robot, simulation, scene, vision stand-in, campaigns and reports.
