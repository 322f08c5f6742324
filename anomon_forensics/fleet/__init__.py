"""Fleets of logs: analysis spread over a Ray cluster, and the fleet's summary."""
