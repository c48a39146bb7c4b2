"""AntMutilated: Ant-v5 with one leg's distal shin shortened (the paper's morphological-damage test)."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence

import mujoco
import numpy as np

from .ant import ACTION, STATE_ROWS, Ant, AntConfig
from .task import Frame, document_spaces, register_task
from .wrappers import register_gymnasium

#: Leg names of this task -> (the ankle capsule of that leg in Gymnasium's ant.xml, its direction).
#: The names follow the ant's geometry, with +x (the rewarded direction) as front and +y as left;
#: the XML's own body names do not (its "front_right_leg" points to -x, +y):
#:
#: | leg | ant.xml body     | ankle geom         | hip, ankle joints | actuators (action indices) |
#: |-----|------------------|--------------------|-------------------|----------------------------|
#: | FL  | front_left_leg   | left_ankle_geom    | hip_1, ankle_1    | 2, 3                       |
#: | RL  | front_right_leg  | right_ankle_geom   | hip_2, ankle_2    | 4, 5                       |
#: | RR  | back_leg         | third_ankle_geom   | hip_3, ankle_3    | 6, 7                       |
#: | FR  | right_back_leg   | fourth_ankle_geom  | hip_4, ankle_4    | 0, 1                       |
LEG_GEOMS: dict[str, tuple[str, tuple[float, float]]] = {
    "FL": ("left_ankle_geom", (0.4, 0.4)),
    "RL": ("right_ankle_geom", (-0.4, 0.4)),
    "RR": ("third_ankle_geom", (-0.4, -0.4)),
    "FR": ("fourth_ankle_geom", (0.4, -0.4)),
}
#: Leg codes reported in info["mutilated_leg"].
LEGS: tuple[str, ...] = ("none", "FR", "FL", "RL", "RR")


@dataclasses.dataclass(frozen=True)
class _MutilationConfig:
    """The mutilation's keyword arguments (the first of han/AntMutilated-v0's)."""

    #: leg whose ankle capsule is shortened: "none", "FR", "FL", "RL" or "RR" (see LEG_GEOMS).
    leg: str = "none"
    #: several legs spread over the simulations (sim i gets legs[v_i % len(legs)], v_i its variant
    #: index: i in a plain pool, the rollout's repeat in training); overrides leg.
    legs: Sequence[str] | None = None
    #: remaining fraction of the ankle capsule's length (its cylinder, 0.566 m in the stock model).
    shin_fraction: float = 0.25


@dataclasses.dataclass(frozen=True)
class AntMutilatedConfig(AntConfig, _MutilationConfig):
    """Keyword arguments of han/AntMutilated-v0: the mutilation's (first: dataclasses put the fields
    of the last base first), then Ant-v5's, with the paper's values where they differ (below)."""

    #: weight of sum(clipped cfrc_ext**2) in the reward (the paper's 1e-4; 0 runs on the fast batch).
    contact_cost_weight: float = 1e-4
    #: append the clipped cfrc_ext of every body but the world; off as in the paper (27-dim obs).
    include_cfrc_ext_in_observation: bool = False


def _ankle_pattern(geom: str) -> re.Pattern:
    return re.compile(r'(<geom\s+fromto=")([^"]*)("\s+name="' + re.escape(geom) + '")')


@register_task
@document_spaces(
    """
    Observation (27, float64; +78 with include_cfrc_ext_in_observation=True, +2 with
    exclude_current_positions_from_observation=False):
"""
    + STATE_ROWS
    + ACTION
)
class AntMutilated(Ant):
    """Ant-v5 with one leg's distal shin (its ankle capsule) shortened to `shin_fraction` (25 %).

    The ankle capsule of the chosen leg runs from the ankle joint along the leg; its length (the
    capsule's cylinder, 0.4 * sqrt(2) = 0.566 m) is cut to 25 %, 0.141 m, the radius (0.08 m) kept.
    The ankle bodies have no explicit inertial, so the compiler derives the shin's mass and inertia
    from the shortened geom (density 5): the cylinder's share scales with the length, the two
    hemispherical caps stay. `legs` spreads variants over the simulations of one pool (the paper
    trains on none, FR, FL and tests on RL, RR); the variants share MjData's layout. Leg names
    follow the ant's geometry (front = +x, left = +y); see LEG_GEOMS for the XML names.

    Reward, termination, reset: Ant-v5's, with the paper's weights (ctrl 0.5, contact 1e-4, healthy z
    (0.2, 1.0), reset noise 0.1; Ant-v5's contact default is 5e-4).
    The paper's episodes last 500 steps (max_episode_steps). Info adds `mutilated_leg`, the index
    of each simulation's leg in LEGS (0 none, 1 FR, 2 FL, 3 RL, 4 RR).

    """

    task_id = "han/AntMutilated-v0"
    morphologies = LEGS
    morphology_keywords = ("leg", "legs")
    Config = AntMutilatedConfig
    max_episode_steps = 500

    def __init__(self, config=None, **kwargs):
        super().__init__(config, **kwargs)
        c = self.config
        legs = (c.leg,) if c.legs is None else tuple(c.legs)
        if isinstance(c.legs, str) or not legs:
            raise ValueError(f"legs must be a non-empty sequence of leg names, got {c.legs!r}")
        for leg in legs:
            if leg not in LEGS:
                raise ValueError(f"unknown leg {leg!r}; valid legs: {', '.join(LEGS)}")
        if not 0 < c.shin_fraction <= 1:
            raise ValueError(f"shin_fraction must be in (0, 1], got {c.shin_fraction!r}")
        self.legs = legs

    # ---- model ----------------------------------------------------------------------------------

    def variant_xml(self, leg: str) -> str:
        """The stock XML with the ankle capsule of leg (a name in LEGS) shortened."""
        xml = super().model_xml()
        if leg == "none":
            return xml
        geom, _ = LEG_GEOMS[leg]
        pattern = _ankle_pattern(geom)

        def shorten(match: re.Match) -> str:
            start_end = np.array(match.group(2).split(), float)
            start, end = start_end[:3], start_end[3:]
            end = start + self.config.shin_fraction * (end - start)
            text = " ".join(repr(float(v)) for v in (*start, *end))
            return match.group(1) + text + match.group(3)

        xml, count = pattern.subn(shorten, xml)
        if count != 1:
            raise ValueError(f"{self.config.xml_file!r} has no ankle capsule {geom!r} given by fromto")
        return xml

    def model_xml(self) -> str:
        return self.variant_xml(self.legs[0])

    def build_models(self, num_envs: int, variants: np.ndarray) -> list[mujoco.MjModel]:
        models = {leg: self.compile(self.variant_xml(leg)) for leg in dict.fromkeys(self.legs)}
        self.sim_legs = tuple(self.legs[int(v) % len(self.legs)] for v in variants)
        if len(models) == 1:
            return [models[self.legs[0]]]
        return [models[leg] for leg in self.sim_legs]

    def setup(self, sims):
        super().setup(sims)
        self._leg_index = np.array([LEGS.index(leg) for leg in self.sim_legs], np.int64)

    def info(self, frame: Frame):
        out = super().info(frame)
        out["mutilated_leg"] = self._leg_index.copy() if frame.ids is None else self._leg_index[frame.ids]
        return out


register_gymnasium(AntMutilated.task_id)
