"""hsim's tasks as Gymnasium environments: :class:`HsimEnv` (:mod:`hsim.envs.env`), one id per task scene
(:mod:`hsim.envs.registration`), registered on ``import hsim``."""

from hsim.envs.registration import env_id, register_envs, task_scenes

__all__ = ["HsimEnv", "env_id", "register_envs", "task_scenes"]


def __getattr__(name: str):  # HsimEnv imports the loop: only when asked for
    if name == "HsimEnv":
        from hsim.envs.env import HsimEnv

        return HsimEnv
    raise AttributeError(name)
