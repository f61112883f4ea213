"""The backbone protocol: what ``raco_py.Runtime(dataset, backbone=obj)`` calls.

A run with a Python backbone is serial, in episode order (a stateful policy sees a
deterministic sequence of calls); each call holds the GIL. A backbone that runs faster on
batches (a GPU model) may also define ``coarse_goal_batch(episodes, scenes)`` and
``stage2_action_batch(episodes, states)`` (lists in, a list of one result per input out, each
what the single-episode method returns): the runtime then asks for a batch's coarse goals in
one call and flies the batch's Stage 2 in lock step, one call per step over the episodes still
flying. A batch holds up to the object's ``batch_size`` episodes (an int, default 32). Each
episode must get what a call of its own would. An exception raised by the object
stops the run and surfaces as ``raco_py.RacoError`` naming the backbone and the exception,
with the exception as ``__cause__``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Optional, Protocol, Sequence, Union, runtime_checkable

if TYPE_CHECKING:
    from raco_py._native import SceneInfo


@runtime_checkable
class Backbone(Protocol):
    """A two-stage UAV-VLN model RACO wraps.

    ``episode`` holds only what the agent is told: ``key`` (opaque, stable), ``map_name``,
    ``instruction``, ``start_xyz``, ``start_yaw_rad`` — no ground truth.

    ``state`` (Stage 2): ``position`` [x, y, z], ``yaw_rad``, ``handoff`` [x, y] and
    ``handoff_yaw_rad`` (where Stage 2 began, and the heading there), ``coarse_goal`` [x, y, z] (the goal Stage 1 flew to, after any pre-stage
    correction), ``step`` (Stage-2 actions so far), ``actions_left`` (of the episode budget
    of 20) and ``trajectory`` (an (n, 3) float64 array of the poses so far).

    Optional members: ``text_feature(episode) -> Sequence[float] | None``, a text feature of
    the instruction in the map's image-feature space (length ``scene.image_dim``), used by
    RACO's candidate selector; ``name: str`` (default: the class name); and
    ``fingerprint: str``, what fixes the backbone's behaviour (a checkpoint's sha256, a
    version). A bundle trained with the backbone (``raco_training.fit(..., backbone=obj)``)
    records its name and the fingerprint's sha256, and a Runtime refuses that bundle with a
    backbone whose name or fingerprint differs (without a fingerprint, the name alone binds).
    """

    def coarse_goal(
        self, episode: dict[str, Any], scene: "SceneInfo"
    ) -> Union[dict[str, Any], Sequence[float]]:
        """g0: ``{"coarse_goal": [x, y, z], "object_scores": [(id, score), ...] | {id: score}}``
        or the point alone (``[x, y]``: z is the map's flight altitude)."""
        ...

    def stage2_action(
        self, episode: dict[str, Any], state: dict[str, Any]
    ) -> Optional[Sequence[float]]:
        """``None`` stops; ``[x, y]`` is one coarse step (up to 10 primitives of 5 m / 30°)
        toward that point."""
        ...
