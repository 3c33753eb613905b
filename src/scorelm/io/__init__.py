"""Readers, writers and stores.

- :mod:`.cascade`: TI MMWCAS raw captures (``*_data.bin`` / ``*_idx.bin`` per device), reader and writer.
- :mod:`.radr`: the Rad-R ``training_cache.h5``.
- :mod:`.stores`: the project's IQ stores and token stores (atomic HDF5, one file per recording).

Every reader is a :class:`scorelm.recordings.FrameSource` yielding canonical frames
complex64 ``(n_loops, n_samples, n_channels)`` plus :class:`scorelm.recordings.FrameInfo`.
"""
from .cascade import CascadeCapture, read_index, tx_order_from_json, write_cascade_capture
from .radr import RadRCache, write_radr_cache
from .stores import (IQStore, IQStoreWriter, TokenStoreWriter, config_hash, iq_store_path, is_complete,
                     load_frameset, read_token_store, token_store_path, write_iq_store)

__all__ = ["CascadeCapture", "read_index", "tx_order_from_json", "write_cascade_capture", "RadRCache",
           "write_radr_cache", "IQStore", "IQStoreWriter", "TokenStoreWriter", "config_hash", "iq_store_path",
           "is_complete", "load_frameset", "read_token_store", "token_store_path", "write_iq_store"]
