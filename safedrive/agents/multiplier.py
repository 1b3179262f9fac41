"""The Lagrange multiplier of PPO-Lagrangian: the price of a unit of cost, learned from episodic costs.

Two update rules, chosen by ``rule``, both fed once per batch with the batch's mean episodic cost
``J_c`` and the cost limit ``d``:

- ``"gradient"``: projected gradient ascent on the dual, ``lambda <- clip(lambda + lr * (J_c - d), 0, max)``.
- ``"pid"``: the PID Lagrangian of Stooke et al. (2020), "Responsive Safety in Reinforcement Learning by
  PID Lagrangian Methods". With ``delta = J_c - d``:
  ``I <- max(0, I + ki * delta)``, ``P = ema(delta)``, ``D = max(0, ema(J_c) - ema(J_c) delay updates ago)``,
  ``lambda = clip(kp * P + I + kd * D, 0, max)``. ``I`` starts at ``init``, so ``lambda`` starts at ``init``.

The state (``state_dict``) holds only plain Python numbers, lists and strings, so that it can be saved in a
checkpoint read with ``torch.load(weights_only=True)`` and a resumed run continues exactly.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from transforms.args import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, UNIT_OPEN_LOW, Number, OneOf, check

__all__ = ["RULES", "Lagrange"]

RULES = ("gradient", "pid")


class Lagrange:
    """A Lagrange multiplier for the constraint ``J_c <= cost_limit``, updated once per batch.

    Args:
        cost_limit: the limit ``d`` on the expected episodic cost; finite and ``>= 0``.
        rule: ``"gradient"`` or ``"pid"``.

    Keyword Args:
        init: the multiplier's initial value, ``0 <= init <= max``. Defaults to ``0.0``.
        max: the multiplier's upper bound. Defaults to ``100.0``.
        lr: the gradient rule's step size, ``> 0``. Defaults to ``0.05``.
        kp: the PID rule's proportional gain, ``>= 0``. Defaults to ``0.1``.
        ki: the PID rule's integral gain, ``>= 0``. Defaults to ``0.01``.
        kd: the PID rule's derivative gain, ``>= 0``. Defaults to ``0.01``.
        ema_alpha: the weight of the newest cost in the PID rule's EMAs, ``0 < ema_alpha <= 1``
            (``ema <- (1 - ema_alpha) * ema + ema_alpha * x``; ``1`` means no smoothing). The EMAs
            start at the first cost seen. Defaults to ``0.1``.
        delay: how many updates back the derivative looks, an integer ``>= 1``; until that many
            updates have happened, the oldest EMA seen stands in. Defaults to ``10``.

    Raises:
        ValueError: a parameter is out of range (the message names it).

    Examples:
        >>> lagrange = Lagrange(cost_limit=0.25, rule="gradient", lr=0.5, max=0.5)
        >>> lagrange.update(0.75)  # 0 + 0.5 * (0.75 - 0.25)
        0.25
        >>> lagrange.update(2.25)  # 0.25 + 0.5 * 2.0, clipped at max
        0.5
        >>> lagrange.update(0.0)  # 0.5 - 0.5 * 0.25
        0.375
    """

    def __init__(
        self,
        cost_limit: float,
        rule: str = "gradient",
        *,
        init: float = 0.0,
        max: float = 100.0,
        lr: float = 0.05,
        kp: float = 0.1,
        ki: float = 0.01,
        kd: float = 0.01,
        ema_alpha: float = 0.1,
        delay: int = 10,
    ) -> None:
        self.rule = check("rule", rule, OneOf(RULES))
        self.cost_limit = float(check("cost_limit", cost_limit, NON_NEGATIVE))
        self.init = float(check("init", init, NON_NEGATIVE))
        self.max = float(check("max", max, Number(self.init, text=f">= init ({self.init})")))
        self.lr = float(check("lr", lr, POSITIVE))
        self.kp, self.ki, self.kd = (float(check(k, v, NON_NEGATIVE)) for k, v in (("kp", kp), ("ki", ki), ("kd", kd)))
        self.ema_alpha = float(check("ema_alpha", ema_alpha, UNIT_OPEN_LOW))
        self.delay = int(check("delay", delay, AT_LEAST_ONE))
        self._value = self.init
        self._integral = self.init
        self._cost_ema: float | None = None
        self._history: list[float] = []
        self._updates = 0

    @property
    def value(self) -> float:
        """The current multiplier ``lambda``."""
        return self._value

    def update(self, episode_cost: float) -> float:
        """Updates the multiplier from the batch's mean episodic cost ``J_c`` and returns the new value.

        Raises:
            ValueError: ``episode_cost`` is not a finite number.
        """
        cost = float(check("episode_cost", float(episode_cost), Number()))
        self._updates += 1
        if self.rule == "gradient":
            self._value = min(max(self._value + self.lr * (cost - self.cost_limit), 0.0), self.max)
        else:
            self._value = self._pid_update(cost)
        return self._value

    def _pid_update(self, cost: float) -> float:
        delta = cost - self.cost_limit
        self._integral = max(0.0, self._integral + self.ki * delta)
        if self._cost_ema is None:
            self._cost_ema = cost
        else:
            self._cost_ema += self.ema_alpha * (cost - self._cost_ema)
        # ema(delta) = ema(J_c) - d: both EMAs start at their first sample and share ema_alpha
        proportional = self._cost_ema - self.cost_limit
        delayed = self._history[0] if self._history else self._cost_ema
        derivative = max(0.0, self._cost_ema - delayed)
        self._history = [*self._history, self._cost_ema][-self.delay :]
        return min(max(self.kp * proportional + self._integral + self.kd * derivative, 0.0), self.max)

    def state_dict(self) -> dict[str, Any]:
        """The multiplier's state as plain Python values (safe for ``torch.load(weights_only=True)``)."""
        return {
            "rule": self.rule,
            "value": self._value,
            "integral": self._integral,
            "cost_ema": self._cost_ema,
            "history": list(self._history),
            "updates": self._updates,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a state from :meth:`state_dict`, so that the next update continues exactly.

        Raises:
            ValueError: the state was saved by the other rule.
        """
        if state["rule"] != self.rule:
            raise ValueError(f"rule mismatch: the state is for {state['rule']!r}, this multiplier uses {self.rule!r}")
        self._value = float(state["value"])
        self._integral = float(state["integral"])
        self._cost_ema = None if state["cost_ema"] is None else float(state["cost_ema"])
        self._history = [float(v) for v in state["history"]][-self.delay :]
        self._updates = int(state["updates"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(rule={self.rule!r}, cost_limit={self.cost_limit}, value={self._value:.6g})"
