"""Ingest: MCAP recordings, CAN logs and live CAN buses as one stream of sample blocks.

Not built yet (issue 4); the package exists so that the layout tells the data
flow ingest → detectors → twin → sinks.
"""
