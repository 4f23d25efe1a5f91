"""The tracker: a session, a sized body model, the likelihood and a sampling strategy, frame by frame."""

from pfmocap.tracking.config import InitConfig, OutputConfig, TrackConfig
from pfmocap.tracking.tracker import Tracker, TrackResult, search_space, track

__all__ = ["InitConfig", "OutputConfig", "TrackConfig", "TrackResult", "Tracker", "search_space", "track"]
