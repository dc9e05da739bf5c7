"""Every size threshold of the engine, one line each: what it trades, and the test or
bench row that measures or checks it.

The measurements behind the values are in docs/performance.md ("Thresholds"). Each
constant has one use, so changing one changes one choice: the chunk of small batches,
the pipeline's batches and the sharded batches have bounds of their own. Modules read
them from here (``from .thresholds import ...``); nothing sets them at run time.
"""

from __future__ import annotations

__all__ = ["UNROLL_SUBSTEPS", "CHUNK", "SMALL_BATCH", "SMALL_CHUNK", "SLICE_BYTES", "PIPELINE_BATCH",
           "PIPELINE_RUNS", "PIPELINE_BYTES", "SHARD_BATCH", "QUEUE_RUNS", "HOIST_RUNS", "HOIST_BYTES",
           "ALIAS_BYTES", "ALIAS_PAD_RUNS", "ALIAS_MIN_RUNS", "RECORD_GRID_BYTES", "STREAM_BATCH",
           "STREAM_LANES", "UPDATE_BLOCK"]

# --- a trial's compiled code (engine/trial.py, engine/batch.py) -----------------------
UNROLL_SUBSTEPS = 2  # substeps written out (more: a fori_loop): speed against compile time; bench --substeps
CHUNK = 256  # samples per scan chunk: a cut trial's extra samples against per-chunk tests; bench batch 1024
SMALL_BATCH = 4  # batches up to this many runs scan chunks of SMALL_CHUNK, larger ones of CHUNK; bench batch 1
SMALL_CHUNK = 16  # slices of u under 512 B (kernels run in the caller's thread) against chunk cost; bench batch 1
UPDATE_BLOCK = 64  # samples per block of an encoder's update: temporaries reused against 2 w // 2 rows re-read; bench --real-arm

# --- pipelined trials (engine/pipeline.py, planner.pipeline_width) --------------------
SLICE_BYTES = 512  # the pipeline's slices of u at XLA's in-thread bound against steps per chunk; test_pipeline.py
PIPELINE_BATCH = 4  # batches pipelined by default: kernels filled against trials run in vain; paper table
PIPELINE_RUNS = 32  # trial-runs per pipelined call: kernels' fixed cost spread against a run's waste; bench batch 1
PIPELINE_BYTES = 2 ** 30  # a pipelined call's rows of u and positions: width against memory; bench single-dt 1e-5

# --- devices (planner.py, engine/parallel.py, engine/runtime.py) ----------------------
SHARD_BATCH = 5  # batches sharded by default from this size: one device's one-kernel loop against cores; paper table
QUEUE_RUNS = 4  # runs per CPU device run as a queue: no lanes spent on stopped runs against lockstep; paper table
HOIST_RUNS = 8  # runs per device whose trial loop is one (one-thread) kernel against vector kernels; test_runtime.py
HOIST_BYTES = 24 * 1024  # the one-kernel loop bound: a sample of HOIST_RUNS paper-arm runs (2.6 KiB each); test_runtime.py
ALIAS_BYTES = 4096  # device shares whose float rows take a multiple of this are padded (4K aliasing); bench batch 1024
ALIAS_PAD_RUNS = 8  # runs padded onto such a share: aliasing removed against extra work; test_device_layout.py
ALIAS_MIN_RUNS = 1024  # smaller shares stay unpadded (no gain measured below); test_device_layout.py, bench batch 1024

# --- memory (engine/memory.py) --------------------------------------------------------
RECORD_GRID_BYTES = 128 * 2 ** 20  # grids recorded every trial: device memory against a measuring rerun; test_subbatch.py

# --- the streamed queue (executors/streaming.py, planner.schedule) --------------------
STREAM_BATCH = 64  # batches streamed by default from this size: lanes refilled against refills' host work; test_streaming.py
STREAM_LANES = 512  # lanes of a streamed batch: fewer idle at the tail against narrower kernels; bench grid
