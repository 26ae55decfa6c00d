"""locus from Python: the radiation source localization environment and its trained policies.

The environment and the policies run in C++ (the extension ``locus._locus``); this package
re-exports them and adds a PettingZoo-style wrapper:

- ``VectorEnv(config, num_envs, seed=1, threads=1, stream_id=0, critic=True)``: a batch of envs
  stepped together, with automatic reset (the C++ ``env::VectorEnv``'s rule).
- ``Env(config, seed=1)``: one env, one episode at a time; its i-th ``reset()`` plays episode i of
  ``locus-eval --seed seed``.
- ``parallel_env(config, seed=1)``: a PettingZoo ``ParallelEnv``-style env of one episode at a
  time (``agent_0`` ...), with ``action_mask`` in the infos; PettingZoo need not be installed.
- ``Policy(path, config=None, sample_seed=None, threads=1)``: a model file's actor, deciding as
  ``locus-eval --model`` does.

``config`` is a config file's path or its text (text format of ``common/proto/config.proto``).
Errors in what Python passes (a bad config, a wrong-shaped or illegal action array, a model file
of another problem) raise ``ValueError`` with the C++ side's message.
"""

from locus._locus import (  # noqa: F401
    ACTION_FLAG_NO_TARGET,
    ACTION_FLAG_UNREACHABLE,
    ACTION_IDLE,
    NUM_ACTIONS,
    SCENARIOS,
    Env,
    Policy,
    VectorEnv,
    config_text,
    derive_seed,
)
from locus.pettingzoo import ParallelEnv, parallel_env  # noqa: F401

__all__ = [
    "ACTION_FLAG_NO_TARGET",
    "ACTION_FLAG_UNREACHABLE",
    "ACTION_IDLE",
    "NUM_ACTIONS",
    "SCENARIOS",
    "Env",
    "ParallelEnv",
    "Policy",
    "VectorEnv",
    "config_text",
    "derive_seed",
    "parallel_env",
]
