"""The crane itself: parameters, the Lagrangian (reference equations of motion)
and the closed form used for speed.  Knows nothing of controllers or tuning."""
