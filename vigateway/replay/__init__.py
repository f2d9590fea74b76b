"""Replay of CAN logs.

Readers (candump, and python-can's for ASC/BLF/TRC), a fast exact decoder compiled from a
cantools database, writers (JSONL, CSV, Parquet) and bus playback. Nothing here is imported by
the gateway itself: numpy and pyarrow load only for ``vigateway replay``.
"""
