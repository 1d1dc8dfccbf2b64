"""Campaigns: experiments, the benchmark, live campaigns, link sweeps, ablations."""
