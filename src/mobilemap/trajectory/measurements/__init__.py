"""Measurement models of the GNSS/INS error-state filter, one module each (numba-ready).

Every model takes plain numpy arrays (the nominal state and the measurement) and returns
``(y, H, R)``: the innovation ``y = predicted - measured`` (m,), the observation matrix of the
error state ``H`` (m, :data:`~mobilemap.trajectory.measurements.geometry.N_STATES`) and the
measurement covariance ``R`` (m, m). The errors are estimate minus truth (Groves), the attitude
error ``psi`` in n (``R_hat = (I + [psi x]) R``), as in :mod:`mobilemap.trajectory.mechanization`.

- :mod:`.gnss_position` : antenna position with the lever arm and the correlated GNSS error;
- :mod:`.gnss_velocity` : antenna velocity (3D, or horizontal only for NMEA VTG-like data),
  also used for the high-sensitivity receiver;
- :mod:`.gnss_course` : horizontal course over ground (heading from the motion);
- :mod:`.zupt` : zero velocity at rest; :mod:`.nhc` : no lateral / vertical body velocity;
- :mod:`.attitude` : attitude observed by an AHRS; :mod:`.mag_heading` : magnetic heading with
  its bias state.

They are compiled with numba (``cache=True``) and called from the compiled forward loop of
:mod:`mobilemap.trajectory.ekf_kernel`; the ``.py_func`` of each runs the same code in Python.
"""
