"""Speed policies for the occluded crosswalk: the study's POMDP model, its QMDP solution, the belief filter and the
oracle / baseline / QMDP speed policies behind one interface; ``reach``; the learned, position-aware ``pomdp``."""

# The registry first: the policy modules build on its classes, and it registers them, so any import order works.
from policies import speed_policies  # noqa: F401,E402
