"""Truth simulation and Monte Carlo of the filters in time."""
