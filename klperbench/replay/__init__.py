"""Replay: one storage of transitions, and strategies that choose which of them each update trains on."""

from klperbench.replay.base import Batch, SampleContext, Strategy
from klperbench.replay.storage import Storage, Transitions

__all__ = ["Batch", "SampleContext", "Storage", "Strategy", "Transitions"]
