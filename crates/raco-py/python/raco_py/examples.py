"""Example backbones following the protocol ``raco_py.Runtime`` accepts.

A backbone is any object with ``coarse_goal(episode, scene)`` and ``stage2_action(episode,
state)`` (and optionally ``text_feature(episode)`` and ``name``); see ``raco_py.Runtime``.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence

from raco_py._native import SceneInfo

Point = Sequence[float]


class StraightToGoal:
    """Coarse goal = a given point per episode; Stage 2 stops at once.

    ``goals`` maps an episode's runtime ``key`` or its ``(map_name, instruction)`` to an
    ``[x, y]`` point, or is a function ``(episode, scene) -> [x, y]``. Episodes without a goal
    fly to the start position (a zero-length Stage 1). The calls it received are counted in
    ``calls`` (``coarse_goal`` / ``stage2_action``) so tests can check the protocol ran.
    """

    name = "straight-to-goal"

    def __init__(
        self,
        goals: Mapping[str, Point] | Callable[[dict[str, Any], SceneInfo], Point],
        object_scores: Optional[Mapping[str, Sequence[tuple[int, float]]]] = None,
    ) -> None:
        self.goals = goals
        self.object_scores = object_scores or {}
        self.calls = {"coarse_goal": 0, "stage2_action": 0}

    def coarse_goal(self, episode: dict[str, Any], scene: SceneInfo) -> dict[str, Any]:
        self.calls["coarse_goal"] += 1
        if callable(self.goals):
            g = self.goals(episode, scene)
        else:
            g = self.goals.get(episode["key"], episode["start_xyz"][:2])
        return {
            "coarse_goal": [float(g[0]), float(g[1]), scene.flight_z],
            "object_scores": list(self.object_scores.get(episode["key"], [])),
        }

    def stage2_action(self, episode: dict[str, Any], state: dict[str, Any]) -> Optional[Point]:
        self.calls["stage2_action"] += 1
        return None


class Failing:
    """A backbone whose coarse goal raises ``ValueError(message)`` (for error-path tests)."""

    name = "failing"

    def __init__(self, message: str = "backbone exploded") -> None:
        self.message = message

    def coarse_goal(self, episode: dict[str, Any], scene: SceneInfo) -> dict[str, Any]:
        raise ValueError(self.message)

    def stage2_action(self, episode: dict[str, Any], state: dict[str, Any]) -> Optional[Point]:
        return None
