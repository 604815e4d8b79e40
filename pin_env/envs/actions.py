"""The action codecs of the pinning environments: space, decode, encode and mask in one object.

* :class:`GridActions`: a node and a gain index of a grid of G gains, as ``MultiDiscrete([M, G])``
  (node, gain index) or ``Discrete(M · G)`` (flat action a: node a // G, gain index a % G). With
  G = 1 and ``"discrete"`` it is ``Discrete(M)``, the node alone (``pin_env/PinningBudget-v0``).
  Used by ``Pinning-v0``, ``PinningBudget-v0`` and every controller of ``multi_pinning-v0``.
* :class:`ContinuousActions`: ``Box(-1, 1, (2,))``, node by N equal bins over the real nodes, gain on a
  log scale in [w_min, w_max], optionally snapped to L levels (``PinningContinuous-v0``).

A codec knows nothing of the scenario except, where the action's meaning depends on it, the number
of real nodes N passed in. Nodes ≥ N are padding; an action outside the space raises
:class:`~pin_env.errors.ValidationError` naming ``field``.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from pin_env.checks import short_repr
from pin_env.errors import ValidationError

__all__ = ["ACTION_FORMATS", "ContinuousActions", "GridActions", "grid_index"]

#: The layouts of a grid action.
ACTION_FORMATS = ("multi_discrete", "discrete")


def grid_index(gain: float, grid: tuple[float, ...], field: str = "pinning.gains") -> int:
    """Return the index of ``gain`` in a gain grid (relative tolerance 1e-12).

    Parameters
    ----------
    gain : float
        A gain.
    grid : tuple of float
        The grid.
    field : str
        The name in the error.

    Returns
    -------
    int
        g with ``grid[g] == gain`` (to the tolerance).

    Raises
    ------
    ValidationError
        If the gain is not in the grid.
    """
    for g, w in enumerate(grid):
        if abs(gain - w) <= 1e-12 * max(1.0, abs(w)):
            return g
    raise ValidationError(field, gain, f"a gain of this environment's grid {list(grid)}")


def _is_integer_scalar(action: object) -> bool:
    if isinstance(action, (bool, np.bool_)):
        return False
    return isinstance(action, (int, np.integer)) or (
        isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu"
    )


class GridActions:
    """A (node, gain index) action on ``max_nodes`` nodes and a grid of ``num_gains`` gains.

    Parameters
    ----------
    max_nodes : int
        M, the padded number of nodes.
    num_gains : int
        G, the size of the gain grid.
    action_format : {"multi_discrete", "discrete"}
        ``MultiDiscrete([M, G])`` or ``Discrete(M · G)``.
    field : str
        The name of the action in errors (``"action"``; ``"actions['controller_0']"`` in the multi-agent env).

    Examples
    --------
    >>> codec = GridActions(10, 3, "discrete")
    >>> codec.space, codec.decode(7), int(codec.encode(2, 1))
    (Discrete(30), (2, 1), 7)
    """

    def __init__(self, max_nodes: int, num_gains: int, action_format: str, field: str = "action"):
        self.max_nodes, self.num_gains, self.action_format, self.field = max_nodes, num_gains, action_format, field
        if action_format == "multi_discrete":
            self.space: spaces.Space = spaces.MultiDiscrete([max_nodes, num_gains])
        else:
            self.space = spaces.Discrete(max_nodes * num_gains)

    def decode(self, action: object) -> tuple[int, int]:
        """Return the node and gain index of an action of the space.

        Parameters
        ----------
        action : int, ndarray
            An action of :attr:`space`.

        Returns
        -------
        tuple of int
            ``(node, gain index)``; the node may be padding (≥ N).

        Raises
        ------
        ValidationError
            If ``action`` is not in the space.
        """
        M, G = self.max_nodes, self.num_gains
        if self.action_format == "multi_discrete":
            a = np.asarray(action)
            if a.shape != (2,) or a.dtype.kind not in "iu":
                raise ValidationError(
                    self.field, short_repr(action), f"an integer pair (node, gain index) in {self.space}"
                )
            node, g = int(a[0]), int(a[1])
            if not (0 <= node < M and 0 <= g < G):
                raise ValidationError(
                    self.field,
                    short_repr(action),
                    f"node in [0, {M - 1}] and gain index in [0, {G - 1}] ({self.space})",
                )
            return node, g
        if not _is_integer_scalar(action) or not 0 <= int(action) < M * G:
            raise ValidationError(self.field, short_repr(action), f"an integer in [0, {M * G - 1}] ({self.space})")
        return divmod(int(action), G)

    def encode(self, node: int, gain_index: int) -> np.ndarray:
        """Return the action of a node and a gain index (the inverse of :meth:`decode`).

        Parameters
        ----------
        node : int
            The node.
        gain_index : int
            The gain's index in the grid.

        Returns
        -------
        ndarray of int64
            ``[node, gain index]``, or a 0-d array for ``"discrete"``.
        """
        if self.action_format == "multi_discrete":
            return np.array([node, gain_index], dtype=np.int64)
        return np.array(node * self.num_gains + gain_index, dtype=np.int64)

    def mask(self, node_mask: np.ndarray) -> np.ndarray:
        """Return the valid actions (bool) when the nodes of ``node_mask`` may be pinned, with every gain.

        Parameters
        ----------
        node_mask : ndarray of bool, shape (max_nodes,)
            The nodes that may be pinned.

        Returns
        -------
        ndarray of bool
            For ``"discrete"`` one entry per flat action; for ``"multi_discrete"`` the node mask
            followed by the gain mask (sb3-contrib's convention).
        """
        if self.action_format == "multi_discrete":
            return np.concatenate([node_mask, np.ones(self.num_gains, dtype=bool)])
        return np.repeat(node_mask, self.num_gains)

    def sampler_mask(self, mask: np.ndarray) -> np.ndarray | tuple[np.ndarray, ...]:
        """Return what ``space.sample(mask=...)`` takes, from the bool mask of :meth:`mask`.

        Parameters
        ----------
        mask : ndarray of bool
            A mask of :meth:`mask`.

        Returns
        -------
        ndarray or tuple of ndarray
            int8 (Gymnasium's dtype); for ``"multi_discrete"`` a tuple ``(node mask, gain mask)``.
        """
        if self.action_format == "multi_discrete":
            return mask[: self.max_nodes].astype(np.int8), mask[self.max_nodes :].astype(np.int8)
        return mask.astype(np.int8)


class ContinuousActions:
    """A ``Box(-1, 1, (2,))`` action: node by bins over the real nodes, gain on a log scale.

    Parameters
    ----------
    gain_range : tuple of float
        ``(w_min, w_max)``, 0 < w_min < w_max.
    gain_levels : int, optional
        Snap the gain to this many log-spaced levels in [w_min, w_max].

    Examples
    --------
    >>> codec = ContinuousActions((0.5, 50.0))
    >>> node, gain = codec.decode(np.array([-0.4, 0.0], dtype=np.float32), 4)
    >>> node, round(gain, 4)
    (1, 5.0)
    """

    def __init__(self, gain_range: tuple[float, float], gain_levels: int | None = None):
        lo, hi = gain_range
        self.gain_range, self.gain_levels = (lo, hi), gain_levels
        self.space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._log_lo, self._log_span = math.log(lo), math.log(hi) - math.log(lo)
        self.levels = None if gain_levels is None else np.geomspace(lo, hi, gain_levels)

    def decode(self, action: object, num_nodes: int) -> tuple[int, float]:
        """Return the node and gain of an action on a scenario with ``num_nodes`` real nodes.

        Parameters
        ----------
        action : array_like of float, shape (2,)
            An action in [-1, 1]².
        num_nodes : int
            N.

        Returns
        -------
        tuple
            ``(node, gain)``: node = min(⌊(a₀ + 1)/2 · N⌋, N − 1), gain on the log scale (or the level).

        Raises
        ------
        ValidationError
            If ``action`` is not a finite float array of shape (2,) in [-1, 1].
        """
        expected = "a finite float array of shape (2,) in [-1, 1]"
        try:
            a = np.asarray(action, dtype=float) if not isinstance(action, np.ndarray) else action
        except (TypeError, ValueError, OverflowError):
            raise ValidationError("action", short_repr(action), expected) from None
        if a.shape != (2,) or a.dtype.kind != "f" or not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1.0):
            raise ValidationError("action", short_repr(action), expected)
        node = min(int((float(a[0]) + 1.0) / 2.0 * num_nodes), num_nodes - 1)
        u = (float(a[1]) + 1.0) / 2.0
        if self.levels is not None:
            return node, float(self.levels[int(round(u * (self.gain_levels - 1)))])
        return node, float(math.exp(self._log_lo + u * self._log_span))

    def level_of(self, gain: float) -> int:
        """Return the index of the level nearest to ``gain`` (with ``gain_levels``).

        Parameters
        ----------
        gain : float
            A gain.

        Returns
        -------
        int
            The level's index.
        """
        return int(np.argmin(np.abs(self.levels - gain)))

    def encode(self, node: int, gain: float, num_nodes: int) -> np.ndarray:
        """Return a float32 action that pins ``node`` with ``gain`` (the inverse of :meth:`decode`).

        Parameters
        ----------
        node : int
            A real node (< N).
        gain : float
            A gain in [w_min, w_max].
        num_nodes : int
            N.

        Returns
        -------
        ndarray of float32, shape (2,)
            The node's bin centre and the gain's log-scale position (the nearest level with
            ``gain_levels``); exact up to float32 rounding of the gain (relative ~1e-6).

        Raises
        ------
        ValidationError
            If the gain is outside ``gain_range``.
        """
        lo, hi = self.gain_range
        if not lo * (1 - 1e-12) <= gain <= hi * (1 + 1e-12):
            raise ValidationError("pinning.gains", gain, f"a gain in gain_range [{lo:g}, {hi:g}]")
        u = min(1.0, max(0.0, (math.log(gain) - self._log_lo) / self._log_span))
        if self.levels is not None:
            u = self.level_of(gain) / (self.gain_levels - 1)
        return np.array([(2 * node + 1) / num_nodes - 1, 2 * u - 1], dtype=np.float32)
