"""Configuration of the video source, the flow front-end and the estimator."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.config.spec import param


@dataclass(frozen=True)
class VideoConfig:
    latency_s: float = param(0.08, lo=0.0, hi=1.0, unit="s",
                             doc="configured video latency (capture to arrival)")


@dataclass(frozen=True)
class EstimatorConfig:
    pass
