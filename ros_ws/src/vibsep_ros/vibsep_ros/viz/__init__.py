"""The twin's Rerun views: the scene, the offline bag conversion, the live visualizer's sinks.

Modules here import the Rerun SDK as ``import rerun as rr``; with absolute imports that is the
top-level SDK, not this subpackage. This file imports nothing but :mod:`os`: it sets the SDK's
allocator option below before any module here loads the SDK.
"""

import os

# rerun-sdk 0.41 allocates with its bundled mimalloc (v3.1.5), which reads MIMALLOC_* once, when
# the SDK's library loads. A closed .rrd segment frees its chunk index (about 0.9 kB a chunk), but
# with the default purge delay (1000 ms) the visualizer's RSS gave it back a segment or two late
# at times, in no fixed rhythm (launch_scripts/bench_rrd_memory.py, 60 s segments: 218.6-237.0
# MiB from minute 2 to 10); purged at once (0): 214.6-220.3 MiB. A value set by the user is kept.
os.environ.setdefault('MIMALLOC_PURGE_DELAY', '0')
