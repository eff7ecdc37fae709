"""Fixtures of the whole suite."""

import itertools
import os

import pytest

#: DDS domains the suite hands out: 1-199. 0 is everyone's default; 200-232 (the highest Fast
#: DDS's port formula accepts) are the benchmarks' (launch_scripts/bench), so a benchmark run
#: beside the suite cannot cross-talk with its twins: ``/clock`` and ``/diagnostics`` are not
#: namespaced.
FIRST_DOMAIN, DOMAINS = 1, 199
_handed_out = itertools.count()
# Concurrent pytest runs (two developers, a CI job beside a session) start at different places.
_offset = os.getpid() * 37 % DOMAINS


@pytest.fixture(scope='module')
def domain_id():
    """A DDS domain for this test module alone: no other module of the run gets it.

    Twins, probes and node tests of one module talk on it; the next module's leftovers
    (a process still shutting down) cannot cross-talk with it.
    """
    handed_out = next(_handed_out)
    if handed_out >= DOMAINS:
        raise RuntimeError(f'more than {DOMAINS} test modules asked for a DDS domain')
    return FIRST_DOMAIN + (_offset + handed_out) % DOMAINS
