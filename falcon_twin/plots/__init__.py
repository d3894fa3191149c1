"""Plotting, kept apart from the models (matplotlib, headless Agg backend)."""
