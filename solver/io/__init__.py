"""Campaigns in and out: folders and zips, FRF CSV and UFF58, force CSV/HDF5/TDMS."""

from .campaign import (
    CampaignData,
    CampaignSummary,
    campaign_files,
    campaign_zip_bytes,
    read_campaign,
    summarize,
    write_campaign,
)
from .models import Campaign, CutEntry, FrfEntry, SignalsEntry
from .problems import CampaignError, Problem
from .signals import Recording

__all__ = [
    "Campaign", "CampaignData", "CampaignError", "CampaignSummary", "CutEntry", "FrfEntry", "Problem",
    "Recording", "SignalsEntry", "campaign_files", "campaign_zip_bytes", "read_campaign", "summarize",
    "write_campaign",
]
