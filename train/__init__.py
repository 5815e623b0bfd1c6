"""CF-Track training: episode sources (CF-Gen reference libraries, motion clips), the MuJoCo env, rewards, randomization, PPO + AMP.

Everything here is fed by the same pure cores as the Drake diagram (`oc_drake.models`,
`oc_drake.contact_flow`, `oc_drake.observation`, `oc_drake.actions`, `oc_drake.assist`), so the policy
is trained on what the diagram runs. See docs/training.md.
"""
