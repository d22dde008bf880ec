"""A recorded sensor log (joint encoders and a pelvis IMU) streamed through a state observer and an
estimator, sample by sample, as a controller would run them (docs/exoskeleton.md).

The observer (:class:`cfmest.motion.sensors.ImuStateObserver`) turns each sample into Pinocchio
``q, v, a``; :meth:`cfmest.method.estimator.Estimator.step` estimates the foot loads of that frame.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..motion.sensors import ImuStateObserver, ObserverConfig, SensorLog
from .estimator import Estimate


def replay(estimator, log: SensorLog, config: ObserverConfig | None = None, use_velocities: bool = False,
        start_position: bool = True, base_body: str | None = None, stream: bool = True):
    """Stream a :class:`SensorLog` through a new observer and ``estimator.step``, sample by sample.

    Args:
        start_position: start the odometry at the log's true initial base position (else at the origin).
        stream: call ``estimator.step`` each sample (a controller's way); False: observe every sample
            first, then ``estimator.estimate`` on them all (the same numbers, faster; converted models).

    Returns:
        ``(Estimate, [ObservedState])``.
    """
    model = estimator.model
    cfg = config or ObserverConfig()
    dt = float(np.median(np.diff(log.time)))
    obs = ImuStateObserver(model, log.mount, dt, cfg, log.base_position[0] if start_position else None, base_body)
    if tuple(obs.encoder_names) != tuple(log.encoder_names):
        raise InputError("the log's encoders are not the model's")
    frames, states = [], []
    accel = cfg.acceleration == "imu"
    batch = not stream and model.cmap is not None
    for i in range(len(log)):
        st = obs.update(log.angles[i], log.imu(i, accel), log.velocities[i] if use_velocities else None, log.time[i])
        states.append(st)
        if not batch:
            frames.append(estimator.step(st.q, st.v, st.a, st.c, st.time))
    if batch:
        from types import SimpleNamespace

        arr = SimpleNamespace(time=np.array([s.time for s in states]), q=np.array([s.q for s in states]),
                              v=np.array([s.v for s in states]), a=np.array([s.a for s in states]),
                              c=np.array([s.c for s in states]))
        return estimator.estimate(arr), states
    return Estimate.stack(frames, model.output_coordinates), states
