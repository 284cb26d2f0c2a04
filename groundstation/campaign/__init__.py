"""Flight-envelope campaigns: a spec of axes over configuration keys, expanded into validated runs,
run on a Dask cluster, one Parquet row per run. Imports the core and the configuration only: the
flight function is given by the CLI (groundstation/cli/campaign.py)."""

from groundstation.campaign.engine import CampaignSummary, execute, pending_points, run_campaign, warm_up
from groundstation.campaign.outcome import Outcome, bounds_28, classify, disagreements, region_at
from groundstation.campaign.results import ResultStore, make_row, read_results
from groundstation.campaign.spec import (
    Axis,
    CampaignSpec,
    RunPoint,
    config_key,
    expand,
    load_spec,
    parse_spec,
)

__all__ = [
    "Axis",
    "CampaignSpec",
    "CampaignSummary",
    "Outcome",
    "ResultStore",
    "RunPoint",
    "bounds_28",
    "classify",
    "config_key",
    "disagreements",
    "execute",
    "expand",
    "load_spec",
    "make_row",
    "parse_spec",
    "pending_points",
    "read_results",
    "region_at",
    "run_campaign",
    "warm_up",
]
