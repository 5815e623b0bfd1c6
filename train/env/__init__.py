"""The MuJoCo training env: batched physics backends and the CF-Track tracking env.

- `train.env.backend`: `PhysicsBackend`, `CpuBackend` (``mujoco.rollout``), the world layout;
  `train.env.warp_backend`: `WarpBackend` (``mujoco_warp``, optional: ``pip install oc-drake[gpu]``).
- `train.env.episodes`: `Episode`, the `EpisodeSource` protocol and the ``stand`` source;
  `train.env.sources`: CF-Gen plans from a reference library, motion clips, walks to a goal.
- `train.env.reward`: the paper's reward table from the env's step (`PaperReward`).
- `train.env.domain`: the paper's domain randomization as the env's hooks (`PaperRandomization`).
- `train.env.assist`: the assist's pelvis wrench over a batch of worlds.
- `train.env.amp`: the 41-value AMP frame, its 10-frame windows, and the expert windows built from references.
- `train.env.env`: `TrackingEnv`, an rsl-rl style vectorized env.
"""
