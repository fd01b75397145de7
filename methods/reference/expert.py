"""`expert`: each task's scripted demonstrator over privileged simulator state -- the ceiling."""

from __future__ import annotations

from dataclasses import dataclass

from harness.api import POLICY, Method, Policy, TaskSpec
from harness.registry import import_target


@dataclass(frozen=True)
class ExpertConfig:
    pass


class ExpertMethod(Method):
    name = "expert"
    Config = ExpertConfig
    capabilities = frozenset({POLICY})
    privileged = True  # reads Observation.privileged

    @classmethod
    def unsupported_reason(cls, task_cls: type) -> str | None:
        if getattr(task_cls, "expert", None) is None:
            return f"task {task_cls.name!r} has no scripted expert"
        return None

    def policy(self, task: TaskSpec, seed: int) -> Policy:
        from harness.catalog import TASKS

        task_cls = TASKS.get(task.name)
        reason = self.unsupported_reason(task_cls)
        if reason:
            raise ValueError(reason)
        factory = import_target(task_cls.expert, f"expert of {task.name!r}")
        return factory(task_cls, task, seed, **task_cls.expert_args)
