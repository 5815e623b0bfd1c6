"""CF-Track training: the MuJoCo env, rewards, randomization, AMP and the PPO runner (to come).

The env is fed by the same cores as the Drake diagram (`oc_drake.models`, the contact-flow and
observation cores); today this package holds only that promise and its import test.
"""
