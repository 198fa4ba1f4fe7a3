"""Ingest: MCAP recordings, CAN logs and live CAN buses as one stream of sample blocks.

- :mod:`ingest.blocks`: ``SampleBlock`` and ``Gap``, the items of every stream.
- :mod:`ingest.source`: the ``Source`` base class, ``SourceReport``, ``TimeWindow`` and the reader
  registry (``open_source``, ``register_reader``).
- :mod:`ingest.mcap_source`, :mod:`ingest.can_source`, :mod:`ingest.live`: the sources.
- :mod:`ingest.can_decode`: DBC layout → vectorised decoding, cantools for ordinary signals, J1939.
- :mod:`ingest.mapping`: which channel is which role of which wheel, with unit conversion.

Documentation: ``docs/ingest.md``.
"""
