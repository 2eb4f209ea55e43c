"""Alignment in motion aided by GNSS, in owned parts: the error states (states), the strapdown
(navigation), the IMU's samples on their own clock (timeline), the coarse step with its Monte
Carlo covariance (coarse), the error model (errormodel), the heading hypotheses (bank), the
fine filter (fine), its gains, the Kalman filter's and the ODF's (gains), the consistency checks
and claims (consistency), the physics and clock checks of the two logs (checks), the driver
(driver) and the report's fields (report)."""
