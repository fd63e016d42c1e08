"""Navigation strategies, by name: ``STRATEGIES`` and ``make_strategy``.

A strategy implements :class:`drone.strategies.base.Strategy`; registering it here makes
it available to ``[drone] strategy`` and ``--strategy`` without touching the core.
"""

from __future__ import annotations

from drone.strategies.base import Strategy, StrategyConfig
from drone.strategies.paper import PaperStrategy
from drone.strategies.pursuit import PursuitStrategy
from shared.errors import ScenarioError
from shared.scenario import Scenario

STRATEGIES: dict[str, type[Strategy]] = {
    PaperStrategy.name: PaperStrategy,
    PursuitStrategy.name: PursuitStrategy,
}


class UnknownStrategyError(ScenarioError):
    """A strategy name that is not in :data:`STRATEGIES`."""

    def __init__(self, source: str, key: str, name: str) -> None:
        self.name = name
        self.known = tuple(STRATEGIES)
        super().__init__(source, key, name, f"unknown strategy (known: {', '.join(self.known)})")


def make_strategy(
    name: str,
    scenario: Scenario,
    key: str = "[drone] strategy",
    position_tol_m: float = 0.0,
    position_sd_m: float = 0.0,
) -> Strategy:
    """The strategy ``name`` for ``scenario``; ``key`` says where the name came from;
    ``position_tol_m``, ``position_sd_m``: the vehicle's position-hold error and the
    error of its reported position (StrategyConfig)."""
    cls = STRATEGIES.get(name)
    if cls is None:
        raise UnknownStrategyError(scenario.source, key, name)
    return cls(StrategyConfig.from_scenario(scenario, position_tol_m, position_sd_m))


__all__ = ["STRATEGIES", "Strategy", "StrategyConfig", "UnknownStrategyError", "make_strategy"]
