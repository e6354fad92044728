"""GPD- and PointNetGPD-style baselines: candidates sampled on the observed cloud, classified."""
