"""A fourth learner, as a user of selfsup-grasp would add one from a package of their own: one
folder and one entry point (`tests/test_learners.py` installs it for a run). It learns the
closing angle that lifts the biggest thing on the table."""
