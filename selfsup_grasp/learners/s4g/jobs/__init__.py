"""s4g: its simulator jobs and table kinds, the pipeline floor's part of the learner (nothing generic
imports it)."""
