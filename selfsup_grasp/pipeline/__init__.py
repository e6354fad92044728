"""Everything that runs the simulator or chains runs: trials, campaigns, test sets, stages,
robot tests, benchmarks, the paper's tables."""
