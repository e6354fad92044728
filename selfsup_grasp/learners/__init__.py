"""One folder per learner: its net, its data, its training and its policies."""
