"""The closed loop: one episode (:mod:`hsim.loop.episode`), runs of many (:mod:`hsim.loop.runner`).

The flow of one decision, module by module: the episode renders and asks the
policy (:mod:`hsim.policies`); :mod:`hsim.loop.decisions` gates the sub-task
with the robot's own record; :mod:`hsim.world.targets` back-projects the
pixels; the sub-task's action (:mod:`hsim.actions`) drives the controllers;
:mod:`hsim.loop.diagnosis` says afterwards what went wrong, if anything;
:mod:`hsim.loop.stopped` records a run that a full disk stopped.
"""

from hsim.loop.config import RunConfig
from hsim.loop.episode import Episode, Resources, run_episode
from hsim.loop.runner import RunInterrupted, format_episode_line, run_episodes, summarize

__all__ = ["Episode", "Resources", "RunConfig", "RunInterrupted", "format_episode_line", "run_episode",
           "run_episodes", "summarize"]
