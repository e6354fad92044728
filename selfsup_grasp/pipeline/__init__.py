"""What every learner uses to run the simulator or chain runs, naming none: trials, campaigns,
robot tests and clutter removal, the comparison, the pool and the scene-job driver, the
benchmarks' timing loop, the table runner and its cells, `reproduce`."""
