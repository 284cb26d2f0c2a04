"""The operator dashboard (viser): ``start_dashboard(app, web_cfg, ...) -> Dashboard``.

``check_bind(host, token)`` is the dashboard's bind rule on its own (a ConfigError, i.e. a
ValueError, beyond loopback without a token), for a CLI that wants to refuse before it starts
anything else.
"""

from web.access import check_bind
from web.dashboard import Dashboard, start_dashboard

__all__ = ["Dashboard", "check_bind", "start_dashboard"]
