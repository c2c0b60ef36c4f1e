"""Offline tools: closed-loop runner, batch sweeps, the paper's error metrics and significance
tests, the Table II reproduction and its plots."""
