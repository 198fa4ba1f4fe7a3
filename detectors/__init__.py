"""Detectors: streaming squeal detection, hub–rim mode identification, resonance.

Not built yet (issue 5).
"""
