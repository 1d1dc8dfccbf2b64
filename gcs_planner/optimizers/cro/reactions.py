"""CRO's four elementary reactions as pure energy-bookkeeping functions (Lam & Li 2010).

Each function takes the energies involved and *the random draws as arguments* and returns
the outcome, so one reaction can be checked by hand (``tests/unit/gcs_planner/optimizers/test_cro.py``). They
implement the acceptance tests and energy shares only; generating the new structures
(the operators) and updating NumHit / MinStruct lives in the engines
(:mod:`gcs_planner.optimizers.cro.python_engine`, :mod:`gcs_planner.optimizers.cro.engine`).

Energy conservation: every accepted reaction shares out exactly the surplus it creates,
so ``sum(PE + KE) + buffer`` is unchanged up to round-off; a rejected reaction changes no
energy. The surplus is split as ``a = s*r``, ``b = s - a`` (rather than ``s*(1 - r)``) so the
two shares add back to ``s`` as exactly as floating point allows.

Seed-paper equations (its section 3.3) and the corrections applied
(docs/method.md §2):

* eq. 13-14 (on-wall): the random factor printed as alpha is ``q ~ U[KELossRate, 1]``; eq. 14's
  left side is the buffer increment, not KE.
* eq. 15-17 (decomposition): the 2010 form; the buffer is drawn on only when
  ``PE + KE < PE1' + PE2'`` and then ``buffer <- (1 - d1 d2) buffer`` (eq. 16 omits the update
  and always uses the buffer); eq. 17's left sides are the children's KE, not PE.
* eq. 18-19 (inter-molecular): ``E_inter = PE1+KE1+PE2+KE2 - PE1' - PE2'`` (eq. 19 prints
  ``+ PE2'``).
* eq. 20-21 (synthesis): as printed.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    "DecompositionOutcome",
    "InterOutcome",
    "OnWallOutcome",
    "SynthesisOutcome",
    "decomposition",
    "inter_ineffective",
    "on_wall_ineffective",
    "synthesis",
]


class OnWallOutcome(NamedTuple):
    """accepted; the molecule's new KE and the new buffer (unchanged if rejected)."""

    accepted: bool
    ke: float
    buffer: float


class DecompositionOutcome(NamedTuple):
    """success; the children's KEs (0 on failure); new buffer; whether the buffer was drawn on."""

    success: bool
    ke1: float
    ke2: float
    buffer: float
    used_buffer: bool


class InterOutcome(NamedTuple):
    """accepted; the two molecules' new KEs (the old ones if rejected)."""

    accepted: bool
    ke1: float
    ke2: float


class SynthesisOutcome(NamedTuple):
    """accepted; the merged molecule's KE (0 if rejected)."""

    accepted: bool
    ke: float


def on_wall_ineffective(pe: float, ke: float, pe_new: float, buffer: float, q: float) -> OnWallOutcome:
    """On-wall ineffective collision: accept ``w' = N(w)`` if ``PE + KE >= PE'``.

    Seed eqs. 13-14, corrected: ``KE' = (PE + KE - PE') q`` and
    ``buffer += (PE + KE - PE')(1 - q)`` with ``q ~ U[KELossRate, 1]`` (printed as alpha,
    which the paper also uses for the decomposition threshold; eq. 14's left side is the
    buffer, not KE).

    Args:
        pe: the molecule's PE before the collision.
        ke: its KE before the collision.
        pe_new: PE' = f(w').
        buffer: the central buffer.
        q: the draw ``U[KELossRate, 1]``.
    """
    surplus = pe + ke - pe_new
    if surplus >= 0.0:
        ke_new = surplus * q
        return OnWallOutcome(True, ke_new, buffer + (surplus - ke_new))
    return OnWallOutcome(False, ke, buffer)


def decomposition(
    pe: float,
    ke: float,
    pe1: float,
    pe2: float,
    buffer: float,
    d1: float,
    d2: float,
    d3: float,
) -> DecompositionOutcome:
    """Decomposition ``w -> w1' + w2'`` with the 2010 buffer rule.

    If ``PE + KE >= PE1' + PE2'``: ``E_dec = PE + KE - PE1' - PE2'``, the buffer is not touched.
    Otherwise ``E_dec = PE + KE + d1 d2 buffer - PE1' - PE2'``; if ``E_dec >= 0`` the buffer
    becomes ``(1 - d1 d2) buffer``, else the reaction fails (the caller adds one hit and
    discards both children). On success ``KE1' = d3 E_dec``, ``KE2' = (1 - d3) E_dec``.

    Seed eqs. 15-17, corrected: eq. 16 always adds ``d1 d2 buffer`` and never updates the
    buffer (which would create energy); eq. 17 writes the children's KE as PE.

    Args:
        pe: the parent's PE.
        ke: the parent's KE.
        pe1: the first child's PE.
        pe2: the second child's PE.
        buffer: the central buffer.
        d1: draw ``U[0, 1]`` (used only when the buffer is needed).
        d2: draw ``U[0, 1]`` (used only when the buffer is needed).
        d3: draw ``U[0, 1]``, the first child's share of ``E_dec``.
    """
    e_dec = pe + ke - pe1 - pe2
    used = False
    new_buffer = buffer
    if e_dec < 0.0:
        share = d1 * d2 * buffer
        e_dec = e_dec + share
        if e_dec < 0.0:
            return DecompositionOutcome(False, 0.0, 0.0, buffer, False)
        new_buffer = buffer - share
        used = True
    ke1 = e_dec * d3
    return DecompositionOutcome(True, ke1, e_dec - ke1, new_buffer, used)


def inter_ineffective(
    pe1: float, ke1: float, pe2: float, ke2: float, pe1_new: float, pe2_new: float, d4: float
) -> InterOutcome:
    """Inter-molecular ineffective collision; the buffer is never touched.

    ``E_inter = PE1 + KE1 + PE2 + KE2 - PE1' - PE2'``; if ``E_inter >= 0``,
    ``KE1' = d4 E_inter`` and ``KE2' = (1 - d4) E_inter``, else both molecules stay.

    Seed eqs. 18-19, corrected: eq. 19 prints ``- PE1' + PE2'``.

    Args:
        pe1: the first molecule's PE before the collision.
        ke1: its KE.
        pe2: the second molecule's PE before the collision.
        ke2: its KE.
        pe1_new: PE of the first molecule's neighbour.
        pe2_new: PE of the second molecule's neighbour.
        d4: draw ``U[0, 1]``.
    """
    e_inter = pe1 + ke1 + pe2 + ke2 - pe1_new - pe2_new
    if e_inter >= 0.0:
        k1 = e_inter * d4
        return InterOutcome(True, k1, e_inter - k1)
    return InterOutcome(False, ke1, ke2)


def synthesis(pe1: float, ke1: float, pe2: float, ke2: float, pe_new: float) -> SynthesisOutcome:
    """Synthesis ``w1 + w2 -> w'``: accept if ``PE1 + KE1 + PE2 + KE2 >= PE'``.

    Then ``KE' = PE1 + KE1 + PE2 + KE2 - PE'`` (seed eqs. 20-21, as printed).

    Args:
        pe1: the first parent's PE.
        ke1: its KE.
        pe2: the second parent's PE.
        ke2: its KE.
        pe_new: PE of the merged structure.
    """
    e = pe1 + ke1 + pe2 + ke2 - pe_new
    if e >= 0.0:
        return SynthesisOutcome(True, e)
    return SynthesisOutcome(False, 0.0)
