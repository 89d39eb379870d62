"""ramo-drake: Reactive Approach Motions (RAMo) for suction bin picking, on Drake."""

__version__ = "0.1.0"
