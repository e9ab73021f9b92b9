"""Baseline policies (fixed modes, optimal fixed, individual and adaptive switching)."""
