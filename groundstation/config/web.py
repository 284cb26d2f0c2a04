"""Configuration of the operator dashboard."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.config.spec import param


@dataclass(frozen=True)
class WebConfig:
    host: str = param("127.0.0.1", doc="bind address; beyond loopback a token is required")
    port: int = param(8080, lo=0, hi=65535, doc="0 = any free port")
    token: str = param("", doc="operator token required for controls (mandatory beyond loopback)")
