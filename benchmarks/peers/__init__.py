"""Embedded MPC peers (DAQP, OSQP, TinyMPC) built from their sources for ``bench_peers.py`` and its tests."""
