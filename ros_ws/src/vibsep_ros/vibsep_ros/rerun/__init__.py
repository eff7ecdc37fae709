"""The twin's Rerun views: the scene, the offline bag conversion, the live visualizer's sinks.

Modules here import the Rerun SDK as ``import rerun as rr``; with absolute imports that is the
top-level SDK, not this subpackage. This file imports nothing on purpose.
"""
