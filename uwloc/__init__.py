"""uwloc: when should an underwater robot surface to localize?

A continuous-space MuJoCo re-implementation and extension of RiskRL (Shek, Torshizi, Williams
and Tokekar, "When to Localize? A Risk-Constrained Reinforcement Learning Approach").
Importing the package registers the gymnasium environment ``uwloc/Localize-v0`` (with its native
vector env for ``gym.make_vec(..., vectorization_mode="vector_entry_point")``).
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"
ENV_ID = "uwloc/Localize-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="uwloc.sim.env:LocalizeEnv",
                 vector_entry_point="uwloc.sim.vector_env:LocalizeVectorEnv")
