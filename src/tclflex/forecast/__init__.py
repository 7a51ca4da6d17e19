"""Forecasters: what the building controllers and the aggregator believe about the next hours."""
