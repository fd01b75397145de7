"""`expert`: each task's scripted demonstrator over privileged simulator state -- the ceiling."""

from __future__ import annotations

from dataclasses import dataclass

from harness.core.api import POLICY, Episode, Method, Policy, TaskInfo, TaskSpec


@dataclass(frozen=True)
class ExpertConfig:
    pass


class ExpertMethod(Method):
    name = "expert"
    Config = ExpertConfig
    capabilities = frozenset({POLICY})
    privileged = True  # its policy is the harness's scripted expert (Episode.privileged)

    @classmethod
    def unsupported_reason(cls, task: TaskInfo) -> str | None:
        return None if task.has_expert else f"task {task.name!r} has no scripted expert"

    def policy(self, task: TaskSpec, episode: Episode) -> Policy:
        if episode.privileged is None:
            raise ValueError("the expert acts through the harness's privileged access (Episode.privileged), "
                             "which this caller did not give")
        return episode.privileged.expert()
