"""flowahead.anticipation: forecasting flow T steps ahead, delay alignment, collisions.

Public names: FlowForecaster (the IGMM forecaster) and its Forecast; the baselines
NaiveForecaster, RidgeForecaster, BatchGMMForecaster; estimate_delay and DelayEstimate;
the collision anticipators, which share one interface (Anticipator: update / signal of one
tick), made by name for a stream (make_anticipator, StreamSpec): CollisionAnticipator
("credit", the paper's credit assignment), TDCollisionValue ("td", TD(lambda)) and
LoomingAnticipator ("looming", time to contact of the flow now and of the forecast flow).
"""

from flowahead.anticipation.alignment import DelayEstimate, candidate_delays, estimate_delay
from flowahead.anticipation.anticipator import (
    ANTICIPATOR_NAMES,
    Anticipator,
    StreamSpec,
    make_anticipator,
)
from flowahead.anticipation.baselines import BatchGMMForecaster, NaiveForecaster, RidgeForecaster
from flowahead.anticipation.collision import CollisionAnticipator, alarms
from flowahead.anticipation.forecast import Forecast, PredictiveMixture
from flowahead.anticipation.forecaster import FlowForecaster
from flowahead.anticipation.looming import LoomingAnticipator, LoomingFeatures
from flowahead.anticipation.stream import ModelFileError, StreamForecaster
from flowahead.anticipation.td import TDCollisionValue

__all__ = [
    "ANTICIPATOR_NAMES",
    "Anticipator",
    "StreamSpec",
    "candidate_delays",
    "make_anticipator",
    "BatchGMMForecaster",
    "CollisionAnticipator",
    "DelayEstimate",
    "FlowForecaster",
    "Forecast",
    "LoomingAnticipator",
    "LoomingFeatures",
    "ModelFileError",
    "NaiveForecaster",
    "PredictiveMixture",
    "RidgeForecaster",
    "StreamForecaster",
    "TDCollisionValue",
    "alarms",
    "estimate_delay",
]
