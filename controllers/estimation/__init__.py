"""State estimation of thesis §3.4: a dual Kalman / unscented Kalman filter with multi-rate sensors.

* :mod:`~controllers.estimation.kinematic_kf` -- stage 1, the Kalman filter (3.44)--(3.55)
  on the kinematic model driven by the biased IMU: pose, velocity and IMU bias;
* :mod:`~controllers.estimation.ukf` -- stage 2, the unscented Kalman filter (3.56)--(3.62)
  on the nominal platform dynamics driven by the cable forces, corrected by the
  bias-free IMU;
* :mod:`~controllers.estimation.estimator` -- the :class:`Estimator` that runs both at the
  control rate on :class:`~cdpr.signals.Measurement` samples and returns a
  :class:`StateEstimate` (the stack's ``z1``, ``z2``).
"""

from controllers.estimation.estimator import Estimator, EstimatorSettings, SensorNoise, StateEstimate
from controllers.estimation.kinematic_kf import KinematicKF, joseph_update
from controllers.estimation.ukf import PlatformModel, PlatformUKF, UnscentedWeights, white_acceleration_q

__all__ = [
    "Estimator",
    "EstimatorSettings",
    "SensorNoise",
    "StateEstimate",
    "KinematicKF",
    "joseph_update",
    "PlatformModel",
    "PlatformUKF",
    "UnscentedWeights",
    "white_acceleration_q",
]
