"""Configuration of the operator dashboard (web/, viser)."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.config.spec import param


@dataclass(frozen=True)
class WebConfig:
    host: str = param("127.0.0.1", doc="bind address; beyond loopback a token is required")
    port: int = param(
        8080,
        lo=0,
        hi=65535,
        doc="0 = any free port; a busy port becomes the next free one (see the URL)",
    )
    token: str = param(
        "",
        secret=True,
        doc="operator token for the controls (mandatory beyond loopback; never logged); prefer the "
        "environment variable GS_WEB_TOKEN or token_file. Empty everywhere: a random one per run, "
        "printed with the URL",
    )
    token_file: str = param("", doc="file whose first line is the operator token")
    allowed_origins: tuple[str, ...] = param(
        (),
        doc="extra browser origins (scheme://host:port) allowed besides the dashboard's own, e.g. "
        "a reverse proxy's",
    )
    poll_rate_hz: float = param(
        20.0,
        lo=1.0,
        hi=60.0,
        unit="Hz",
        doc="how often the dashboard reads the application's snapshot",
    )
    status_rate_hz: float = param(5.0, lo=0.5, hi=30.0, unit="Hz", doc="text panels refresh")
    plot_rate_hz: float = param(10.0, lo=1.0, hi=30.0, unit="Hz", doc="live plots refresh")
    plot_window_s: float = param(40.0, lo=30.0, hi=60.0, unit="s", doc="span of the live plots")
    image_rate_hz: float = param(8.0, lo=1.0, hi=30.0, unit="Hz", doc="camera view refresh")
    image_width_px: int = param(
        480,
        lo=160,
        hi=1920,
        unit="px",
        doc="camera view width (frames are scaled before drawing the flow)",
    )
    jpeg_quality: int = param(70, lo=10, hi=100, doc="camera view JPEG quality")
    flow_scale: float = param(2.0, lo=0.5, hi=50.0, doc="flow vectors drawn this many times longer")
    scene_rate_hz: float = param(10.0, lo=1.0, hi=30.0, unit="Hz", doc="3D pose refresh")
    geometry_rate_hz: float = param(
        2.0, lo=0.2, hi=30.0, unit="Hz", doc="3D normal, window cone, plane and trails refresh"
    )
    trail_points: int = param(600, lo=10, hi=5000, doc="points of the trajectory trails")
    trail_spacing_m: float = param(
        0.05, lo=0.0, hi=10.0, unit="m", doc="minimum distance between two trail points"
    )
    terrain_extent_m: float = param(
        60.0, lo=5.0, hi=1000.0, unit="m", doc="the 3D terrain is drawn this far along the course"
    )
    terrain_width_m: float = param(
        12.0, lo=1.0, hi=500.0, unit="m", doc="the 3D terrain is drawn this wide across the course"
    )
    unlock_attempts: int = param(
        5, lo=1, hi=100, doc="wrong tokens from one client address before it waits unlock_lockout_s"
    )
    unlock_lockout_s: float = param(
        10.0, lo=0.0, hi=3600.0, unit="s", doc="first lock-out; each further one doubles"
    )
    unlock_lockout_max_s: float = param(
        600.0, lo=0.0, hi=86400.0, unit="s", doc="longest lock-out of the back-off"
    )
    request_rate_hz: float = param(
        5.0, lo=0.1, hi=100.0, unit="Hz", doc="control requests per client address (Abort exempt)"
    )
    request_burst: int = param(10, lo=1, hi=1000, doc="control requests allowed in one burst")
