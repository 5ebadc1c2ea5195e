"""Figures and tables drawn from what runs wrote (no runs of their own)."""
