"""Speed policies for the occluded crosswalk: the POMDP model, its QMDP solution, the belief filter and the
oracle / baseline / QMDP speed policies behind one interface."""
