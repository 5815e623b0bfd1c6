"""The paper's evaluation protocol (`oc-drake eval`): fixed randomized episodes, their metrics, reports and backends.

- `protocol`: which episodes an eval runs (`protocol.episode`), fixed by task, seed and index.
- `runner`: one episode in the closed loop and its record (`runner.run_episode`).
- `metrics`: the figures over seeds (`metrics.aggregate`) and the paper's (`metrics.PAPER`).
- `report`: ``results.json``, ``results.md`` and the plots.
- `evaluate`: the eval itself, serial, in worker processes or as Ray tasks, resumable (`evaluate.evaluate`).
"""
