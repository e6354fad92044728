"""The learners, one folder each (the top floor): each registers itself through its plugin
(entry-point group `selfsup_grasp.learners`); nothing below imports them."""
