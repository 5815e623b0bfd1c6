"""The MuJoCo training env: batched physics backends and the CF-Track tracking env.

- `train.env.backend`: `PhysicsBackend`, `CpuBackend` (``mujoco.rollout``), the world layout;
  `train.env.warp_backend`: `WarpBackend` (``mujoco_warp``, optional: ``pip install oc-drake[gpu]``).
- `train.env.episodes`: `Episode`, the `EpisodeSource` protocol and the ``stand`` source.
- `train.env.assist`: the assist's pelvis wrench over a batch of worlds.
- `train.env.amp`: the 41-value AMP frame.
- `train.env.env`: `TrackingEnv`, an rsl-rl style vectorized env.
"""
