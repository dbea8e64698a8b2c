"""Pipeline steps: each wires the project's files to one stage and writes its products.

- :func:`mobilemap.pipeline.sync_step.run_sync`: GPS time of every laser shot
  (``products/shots.npz``).
"""
