"""``keepout``: keep generated futures out of static obstacles (circles and polygons).

    L_keepout = Σ_i ½ ρ_iᵀ (s² I + (1-ᾱ_t) G_i)⁻¹ ρ_i,   ρ_i,ko = relu(m - d_o(p_k^i))

over the real agents i of a row, with one residual per generated future frame
k ≥ H and obstacle o: d_o the signed distance to obstacle o in metres (negative
inside, see :mod:`gftd_keepout.geometry`), m the margin, s the tolerance and G_i
the prior covariance of the intrusions, each read along the direction in which
it grows through the decoder's Jacobian (:func:`gftd_core.plugin.joint_energy`):
a Gaussian energy of the intrusions, taken with the posterior step like every
built-in energy. The term gives these residuals to the sampler
(``agent_residuals``), so beside a goal they are solved in one system with the
goal's. The squared hinge is zero beyond the margin and has a continuous
gradient that points out of the nearest obstacle boundary.

The gradient reaches each walking frame across its path only (:func:`sideways`):
the component along the agent's direction of travel there is dropped, as in
CHOMP's functional gradient of an obstacle cost along a path (Ratliff et al.,
ICRA 2009, without its curvature term). An obstacle on the straight way to a goal
then bends the path around itself instead of pushing the frames back along the
way, where they would stop short of the goal and the goal term would pull them
straight back in. A frame that moves less than the tolerance between its
neighbours has no direction and takes the whole gradient (a standing agent inside
an obstacle is pushed straight out). The energy's value is unchanged.

Obstacles are world metres, ``{"center": [x, y], "radius": r}`` or
``{"points": [[x, y], ...]}``, given inline (Python API) or in a JSON/YAML
file ``{"obstacles": [...]}`` (``file``, the form the CLI needs:
``--guidance rec,keepout:file=obstacles.json``), read when the term is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import torch
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    FiniteFloat,
    Tag,
    TypeAdapter,
    ValidationError,
    field_validator,
)
from torch import Tensor

from gftd_core.plugin import (
    AgentResiduals,
    ParameterError,
    StepContext,
    Term,
    TermParams,
    check_params,
    format_validation_error,
    joint_energy,
)
from gftd_keepout.geometry import circle_distance, polygon_distance

Point = tuple[FiniteFloat, FiniteFloat]


class Circle(BaseModel):
    """A disc ``{"center": [x, y], "radius": r}`` in world metres."""

    model_config = ConfigDict(extra="forbid")
    center: Point
    radius: FiniteFloat = Field(gt=0)

    def signed_distance(self, points: Tensor) -> Tensor:
        center = torch.tensor(self.center, dtype=points.dtype, device=points.device)
        return circle_distance(points, center, self.radius)

    def patch(self, **style: Any) -> Any:
        """The disc as a matplotlib ``Circle`` patch."""
        from matplotlib.patches import Circle as CirclePatch

        return CirclePatch(self.center, self.radius, **style)


class Polygon(BaseModel):
    """A polygon ``{"points": [[x, y], ...]}`` in world metres: 3 or more vertices, either orientation."""

    model_config = ConfigDict(extra="forbid")
    points: list[Point] = Field(min_length=3)

    @field_validator("points")
    @classmethod
    def _has_area(cls, points: list[Point]) -> list[Point]:
        """Shoelace area ½ |Σ x_j y_{j+1} - x_{j+1} y_j| must be positive."""
        pairs = zip(points, points[1:] + points[:1], strict=True)
        twice_area = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in pairs)
        if abs(twice_area) < 1e-9:
            raise ValueError("polygon has zero area (collinear or repeated points)")
        return points

    def signed_distance(self, points: Tensor) -> Tensor:
        vertices = torch.tensor(self.points, dtype=points.dtype, device=points.device)
        return polygon_distance(points, vertices)

    def patch(self, **style: Any) -> Any:
        """The polygon as a closed matplotlib ``Polygon`` patch."""
        from matplotlib.patches import Polygon as PolygonPatch

        return PolygonPatch(self.points, closed=True, **style)


def _shape_tag(value: Any) -> str:
    """``circle`` for a value with a center or radius, else ``polygon`` (picks the error to report)."""
    keys = value if isinstance(value, dict) else getattr(value, "__dict__", {})
    return "circle" if "center" in keys or "radius" in keys else "polygon"


Obstacle = Annotated[Annotated[Circle, Tag("circle")] | Annotated[Polygon, Tag("polygon")], Discriminator(_shape_tag)]


class ObstacleFile(BaseModel):
    """Contents of an obstacle file: ``{"obstacles": [...]}``, JSON or YAML."""

    model_config = ConfigDict(extra="forbid")
    obstacles: list[Obstacle] = Field(min_length=1)


OBSTACLE_STYLE = {"facecolor": "0.92", "edgecolor": "0.25", "hatch": "////", "linewidth": 1.0, "zorder": 0.5}
"""How :meth:`Keepout.draw` shows an obstacle: hatched grey, under the trajectories."""

EXAMPLE = {"obstacles": [{"center": [0.0, 0.0], "radius": 1.0}]}


class KeepoutParams(TermParams):
    """Parameters of ``keepout``: obstacles inline or from a file, and the margin."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [EXAMPLE]})
    obstacles: list[Obstacle] = Field(default_factory=list, description="circles and polygons, world metres")
    file: Path | None = Field(None, description="JSON/YAML file {obstacles: [...]} (relative to the cwd)")
    margin: FiniteFloat = Field(0.2, ge=0, description="clearance kept outside every obstacle, metres")
    tolerance: FiniteFloat = Field(0.05, gt=0, description="accepted intrusion into the margin, metres (energy σ)")


_OBSTACLES = TypeAdapter(list[Obstacle])


def parse_obstacles(values: list[Any]) -> list[Circle | Polygon]:
    """Validate inline obstacles (dicts or models); errors are one-line :class:`ParameterError`."""
    try:
        return _OBSTACLES.validate_python(values)
    except ValidationError as exc:
        raise ParameterError(f"keepout obstacles: {format_validation_error(exc)}") from None


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """``line L, column C: problem`` on one line (PyYAML's own message spans several)."""
    mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None)
    if mark is None or problem is None:
        return " ".join(str(exc).split())
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"


def load_obstacles(path: Path) -> list[Circle | Polygon]:
    """Read and validate an obstacle file ``{"obstacles": [...]}`` (JSON is valid YAML)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
        return ObstacleFile.model_validate(data).obstacles
    except OSError as exc:
        raise ParameterError(f"keepout file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ParameterError(f"keepout file {path}: {_yaml_problem(exc)}") from None
    except ValidationError as exc:
        raise ParameterError(f"keepout file {path}: {format_validation_error(exc)}") from None


def tangents(path: Tensor, still: float) -> Tensor:
    """``(B, N, F, 2)`` unit directions of travel of ``path`` at each frame (central differences; one-sided at
    the ends), zero where a frame's step is under ``still`` metres; without gradient."""
    fixed = path.detach()
    ends = fixed[:, :, 1:2] - fixed[:, :, :1], fixed[:, :, -1:] - fixed[:, :, -2:-1]
    step = torch.cat([ends[0], (fixed[:, :, 2:] - fixed[:, :, :-2]) / 2, ends[1]], dim=2)
    length = step.norm(dim=-1, keepdim=True)
    return torch.where(length > still, step / length.clamp_min(1e-12), torch.zeros_like(step))


def sideways(path: Tensor, tangent: Tensor) -> Tensor:
    """``path`` ``(B, N, F, 2)`` unchanged in value; its gradient keeps, at each frame, only the part across the
    path's direction there (``tangent``, :func:`tangents`; frames with a zero tangent, those that barely move, keep
    the whole gradient). A path that carries no gradient (the line search's evaluations) is returned as it is."""
    if not path.requires_grad:
        return path
    fixed = path.detach()
    change = path - fixed
    return fixed + change - (change * tangent).sum(-1, keepdim=True) * tangent


class Keepout(Term):
    """Keep generated futures out of static circles and polygons (Gaussian energy of the intrusion).

    L_keepout = Σ_i ½ ρ_iᵀ (s² I + (1-ᾱ_t) G_i)⁻¹ ρ_i over the intrusions ρ_i,ko = relu(m - d_o(p_k^i)) (module
    docstring).
    """

    name = "keepout"
    step_rule = "energy"

    def __init__(
        self,
        obstacles: Sequence[Any] = (),
        file: Path | None = None,
        margin: float = 0.2,
        tolerance: float = 0.05,
        **window: float,
    ) -> None:
        check_params(KeepoutParams, "guidance 'keepout'", margin=margin, tolerance=tolerance, **window)
        super().__init__(**window)
        self.obstacles = parse_obstacles(list(obstacles)) + (load_obstacles(file) if file else [])
        if not self.obstacles:
            raise ParameterError("keepout: give obstacles, or file=PATH (CLI: keepout:file=obstacles.json)")
        self.margin, self.tolerance = margin, tolerance

    def signed_distances(self, points: Tensor) -> Tensor:
        """``(..., 2)`` -> ``(..., O)``: the signed distance to every obstacle."""
        return torch.stack([o.signed_distance(points) for o in self.obstacles], -1)

    def outward(self, points: Tensor) -> Tensor:
        """``(..., 2)`` -> ``(..., O, 2)``: the gradient of each obstacle's signed distance at ``points``, without
        gradient (a unit vector out of the nearest boundary)."""
        with torch.enable_grad():
            leaf = points.detach().requires_grad_(True)
            distances = self.signed_distances(leaf)
            grads = [
                torch.autograd.grad(distances[..., o].sum(), leaf, retain_graph=True)[0]
                for o in range(len(self.obstacles))
            ]
        return torch.stack(grads, -2)

    def agent_residuals(self, ctx: StepContext) -> AgentResiduals:
        """The intrusions ``relu(m - d_o(p_k))`` of each future frame k into each obstacle o, growing along minus
        the distance's gradient, across the path (:func:`sideways`)."""
        prob, world, h = ctx.problem, ctx.world, ctx.problem.history_steps
        path = world[:, :, h - 1 :]  # the current frame gives the first step's direction
        along = tangents(path, self.tolerance)
        future = sideways(path, along)[:, :, 1:]
        intrusion = torch.relu(self.margin - self.signed_distances(future))  # (B, N, F, O)
        tangent = along[:, :, 1:].unsqueeze(-2)
        normal = self.outward(future)
        inward = (tangent * normal).sum(-1, keepdim=True) * tangent - normal  # across the path
        b, n, f, o = intrusion.shape
        rows = torch.eye(world.shape[2], dtype=world.dtype, device=world.device)[h:].repeat_interleave(o, dim=0)
        mask = (intrusion > 0) & prob.agent_mask[..., None, None]
        return AgentResiduals(
            intrusion.reshape(b, n, f * o),
            rows,
            inward.reshape(b, n, f * o, 2),
            self.tolerance,
            mask.reshape(b, n, f * o),
        )

    def raw_loss(self, ctx: StepContext) -> Tensor:
        return joint_energy([(self.agent_residuals(ctx), 1.0)], ctx)

    def draw(self, ax: Any, view: Any) -> None:
        """The obstacles as hatched patches, with one legend entry."""
        for n, obstacle in enumerate(self.obstacles):
            label = f"keep-out ({self.name})" if n == 0 else "_nolegend_"
            ax.add_patch(obstacle.patch(label=label, **OBSTACLE_STYLE))
