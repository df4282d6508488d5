"""Analysis of trajectories: metrics (``cranejax.metrics``) and the predicted
rest point and Lyapunov monitor (``equilibrium``)."""
