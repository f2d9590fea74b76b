"""Replay of CAN logs.

Readers (candump, and python-can's for ASC/BLF/TRC), a fast exact decoder compiled from a
cantools database, writers (JSONL, CSV, Parquet) and bus playback. Nothing here is imported by
the gateway itself: numpy and pyarrow load only for ``vigateway replay``.

:func:`decode_log` (``path``, ``dbc``) is one log decoded as one ``pyarrow.Table``, with
picklable arguments: a Dask or Spark job maps it over a fleet's files.
"""

from vigateway.replay.fleet import decode_log

__all__ = ["decode_log"]
