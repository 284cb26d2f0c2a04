"""The vision configuration sections and their conversion to the core's parameters."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.config import ConfigError, load_config
from groundstation.config.vision import latency_params
from groundstation.core.measurement import FlowEstimator


def test_defaults_convert_to_core_parameters():
    cfg = load_config(None)
    fe = cfg.frontend.params(cfg.window)
    assert fe.n_points == 384 and fe.theta0_rad == pytest.approx(np.radians(20.0))
    assert fe.estimator is FlowEstimator.LSQ and fe.fb_check and fe.fit_matrix
    fp = cfg.estimator.params()
    assert fp.flow_model == "matrix" and fp.estimate_slope
    assert fp.grad_max == pytest.approx(np.tan(np.radians(55.0)))
    assert cfg.video.latency_s == 0.08 and cfg.video.latency_online
    assert latency_params(cfg.video).max_latency_s == cfg.video.latency_max_s


def test_overrides_and_errors():
    cfg = load_config(None, ["frontend.estimator=eq10", "window.extra_directions_deg=[-15.0]",
                             "estimator.flow_model=window", "video.latency_s=0.12"])
    fe = cfg.frontend.params(cfg.window)
    assert fe.estimator is FlowEstimator.EQ10
    assert fe.extra_zenith_rad == pytest.approx((np.radians(-15.0),))
    assert cfg.estimator.params().flow_model == "window"
    with pytest.raises(ConfigError, match="frontend.lk_levels"):
        load_config(None, ["frontend.lk_levels=9"])
    with pytest.raises(ConfigError, match="d_min_m < d_init_m"):
        load_config(None, ["estimator.d_init_m=0.05", "estimator.d_min_m=0.1"])
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(None, ["video.fps_max=3"])
