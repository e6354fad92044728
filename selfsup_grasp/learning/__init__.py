"""What every learner shares, below the learners themselves: the registry they join through
their plugins, the training scaffold, the device a run uses and the model-file header."""
