"""CRO's Python engine: reactions drawn in batches and applied with exact bookkeeping.

Private to :mod:`gcs_planner.optimizers.cro.optimizer` (the reference engine; see the batching rule in
that module's docstring). :class:`BatchEngine` works on the solve's
:class:`~gcs_planner.optimizers.cro.state.CroState`, as the compiled engine does
(:mod:`gcs_planner.optimizers.cro.native`): :meth:`BatchEngine.prepare` draws the next batch
of reactions and builds their candidate structures (the operators of
:mod:`gcs_planner.optimizers.cro.operators`, the one-coordinate RCCRO step inline), and
:meth:`BatchEngine.react` applies the acceptance tests and energy shares of
:mod:`gcs_planner.optimizers.cro.reactions` (seed eqs. 13-21 as corrected in docs/method.md §2)
one reaction at a time, in draw order. The hot loops use Python floats and lists: a numpy
call per scalar would cost more than the reaction itself.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gcs_planner.optimizers.base import reflect_clip
from gcs_planner.optimizers.cro.operators import half_total_change, uniform_crossover
from gcs_planner.optimizers.cro.reactions import (
    decomposition,
    inter_ineffective,
    on_wall_ineffective,
    synthesis,
)
from gcs_planner.optimizers.cro.state import CroState
from uavworld.arrays import F64

__all__ = ["REACTIONS", "BatchEngine"]

# Reaction kinds (small ints in the hot loop; names in info and the hook).
_WALL, _DEC, _INTER, _SYN = 0, 1, 2, 3
REACTIONS = ("on_wall", "decomposition", "inter_molecular", "synthesis")


def _bound(v: float, lo: float, hi: float, reflect: bool) -> float:
    """``base.reflect_clip`` on one Python float (the compiled engine's ``_bound`` twin)."""
    if v > hi:
        v = 2.0 * hi - v if reflect else hi
    if v < lo:
        v = 2.0 * lo - v if reflect else lo
    if v > hi:
        v = hi
    return v



class BatchEngine:
    """The Python engine's batch on a :class:`CroState`.

    Attributes:
        state: the solve's state (shared with the optimizer and the compiled engine).
        max_batch: most reactions per batch (1: one reaction per ask/tell round).
        batch: ``(kind, i, j, first row)`` of each reaction of the current batch, in draw order.
        batch_X: the batch's candidate rows (None when no batch is pending).
    """

    def __init__(self, state: CroState, lower: F64, upper: F64, max_batch: int) -> None:
        self.state = state
        self.lower = lower
        self.upper = upper
        self.span = upper - lower
        self._lo = lower.tolist()
        self._hi = upper.tolist()
        self.max_batch = int(max_batch)
        self._carry: tuple[float, float, float] | None = None  # a drawn reaction left for the next batch
        self.batch: list[tuple[int, int, int, int]] = []
        self.batch_X: F64 | None = None
        self._step_c: list[int] = []  # coordinate and new value of each one-coordinate step
        self._step_v: list[float] = []

    def _no_batch(self) -> None:
        self.state.exhausted = True
        self.batch = []
        self.batch_X = None

    def prepare(self, room: int) -> None:
        """Draw the next batch of reactions and build their candidates (:attr:`batch_X`).

        ``room`` is the number of evaluations left; a reaction that does not fit is kept for
        the next call, and with no reaction at all the state is marked exhausted.
        """
        st, prm = self.state, self.state.params
        P = st.size
        if P == 1 and self._carry is None and prm.perturb_one:
            self._prepare_single(room)
            return
        mole_coll, alpha, beta = prm.mole_coll, prm.alpha, prm.beta
        nh, mh, ke = st.nh, st.mh, st.ke
        max_batch = self.max_batch
        touched: set[int] = set()
        batch: list[tuple[int, int, int, int]] = []
        src: list[int] = []  # molecules whose structure gets the neighbourhood step
        special = -1
        rows = 0
        st.need(3 * max_batch)  # the loop below then reads the pool without checks
        pool, pos = st.pool, st.pos
        carry, self._carry = self._carry, None
        while True:
            if carry is not None:
                b, u1, u2 = carry
                carry = None
            else:
                b, u1, u2 = pool[pos], pool[pos + 1], pool[pos + 2]
                pos += 3
            if P == 1 or b > mole_coll:
                i = int(u1 * P)
                j = -1
                if i in touched:
                    self._carry = (b, u1, u2)
                    break
                if nh[i] - mh[i] > alpha:
                    kind, need = _DEC, 2
                else:
                    kind, need = _WALL, 1
            else:
                i = int(u1 * P)
                j = int(u2 * (P - 1))
                if j >= i:
                    j += 1
                if i in touched or j in touched:
                    self._carry = (b, u1, u2)
                    break
                if ke[i] <= beta and ke[j] <= beta:
                    kind, need = _SYN, 1
                else:
                    kind, need = _INTER, 2
            if rows + need > room:
                self._carry = (b, u1, u2)
                break
            if kind == _WALL:
                batch.append((kind, i, j, len(src)))
                src.append(i)
            elif kind == _INTER:
                batch.append((kind, i, j, len(src)))
                src.append(i)
                src.append(j)
            else:
                batch.append((kind, i, j, -1))
                special = kind
            rows += need
            touched.add(i)
            if j >= 0:
                touched.add(j)
            if special >= 0 or len(batch) >= max_batch:
                break
        st.pos = pos
        if not batch:
            self._no_batch()
            return
        X = st.X
        n_src = len(src)
        if n_src == 1:
            i0 = src[0]
            Xb = X[i0 : i0 + 1].copy()
        elif n_src:
            Xb = X[src]  # fancy indexing copies
        else:
            Xb = np.empty((0, X.shape[1]))
        if n_src and prm.perturb_one:
            self._step_one(Xb, src)
        elif n_src:
            Xb += prm.sigma_all * st.rng.standard_normal(Xb.shape)
            reflect_clip(Xb, self.lower, self.upper, reflect=prm.reflect)
        if special >= 0:
            kind, i, j, _ = batch[-1]
            batch[-1] = (kind, i, j, n_src)
            extra = self._decompose(X[i]) if kind == _DEC else self._synthesise(X[i], X[j])
            reflect_clip(extra, self.lower, self.upper, reflect=prm.reflect)
            Xb = np.concatenate((Xb, extra)) if n_src else extra
        self.batch = batch
        self.batch_X = Xb

    def _prepare_single(self, room: int) -> None:
        """Fast path of :meth:`_prepare` for a one-molecule container (common late in a solve).

        Same process: with one molecule every reaction is uni-molecular on it (decomposition
        if ``NumHit - MinHit > alpha``, else on-wall) and a second reaction would always
        touch the same molecule, so a batch is exactly one reaction and the selection draws
        are not needed.
        """
        st, prm = self.state, self.state.params
        X = st.X
        if st.nh[0] - st.mh[0] > prm.alpha:
            if room < 2:
                self._no_batch()
                return
            self.batch = [(_DEC, 0, -1, 0)]
            extra = self._decompose(X[0])
            self.batch_X = reflect_clip(extra, self.lower, self.upper, reflect=prm.reflect)
            return
        if st.pos + 1 > len(st.pool):
            st.need(1)
        if st.npos + 1 > len(st.npool):
            st.need_normal(1)
        c = int(st.pool[st.pos] * X.shape[1])
        st.pos += 1
        v = X.item(0, c) + prm.c1 * st.npool[st.npos]
        st.npos += 1
        v = _bound(v, self._lo[c], self._hi[c], prm.reflect)
        Xb = X[0:1].copy()
        Xb[0, c] = v
        self._step_c, self._step_v = [c], [v]
        self.batch = [(_WALL, 0, -1, 0)]
        self.batch_X = Xb

    def _step_one(self, Y: F64, src: list[int]) -> None:
        """RCCRO neighbourhood on ``Y``'s rows (copies of molecules ``src``), in place.

        One random coordinate per row gets ``+ c1 * N(0, 1)``, then the reflect/clip rule,
        done with Python floats (cheaper than numpy for the few rows of a batch). The
        changed coordinate and value of each row are kept in ``_step_c`` / ``_step_v`` so an
        accepted move is applied to the molecule with one scalar write.
        """
        st, prm = self.state, self.state.params
        n = len(src)
        if st.pos + n > len(st.pool):
            st.need(n)
        if st.npos + n > len(st.npool):
            st.need_normal(n)
        pool, pos, npool, npos = st.pool, st.pos, st.npool, st.npos
        X = st.X
        dim = X.shape[1]
        c1, reflect, lo_l, hi_l = prm.c1, prm.reflect, self._lo, self._hi
        cs: list[int] = []
        vs: list[float] = []
        for k in range(n):
            c = int(pool[pos + k] * dim)
            v = _bound(X.item(src[k], c) + c1 * npool[npos + k], lo_l[c], hi_l[c], reflect)
            Y[k, c] = v
            cs.append(c)
            vs.append(v)
        self._step_c, self._step_v = cs, vs
        st.pos = pos + n
        st.npos = npos + n

    def _decompose(self, w: F64) -> F64:
        """Two children of ``w`` by :func:`half_total_change` (draws from the generator)."""
        prm = self.state.params
        rng = self.state.rng
        idx = np.argsort(rng.random((2, w.size)), axis=1)[:, : prm.ndec]
        if prm.dec_gauss:
            new = w[idx] + prm.sigma_dec * rng.standard_normal(idx.shape)
        else:
            new = self.lower[idx] + self.span[idx] * rng.random(idx.shape)
        return half_total_change(w, idx, new)

    def _synthesise(self, w1: F64, w2: F64) -> F64:
        """One child of ``w1``, ``w2`` by :func:`uniform_crossover`."""
        return uniform_crossover(w1, w2, self.state.rng.random(w1.size) < 0.5).reshape(1, -1)

    def react(self, fl: list[float], hook: Callable[[str, bool], None] | None = None) -> None:
        """Apply the batch's reactions to their costs ``fl``, in draw order (exact sequential bookkeeping).

        ``hook(reaction_name, accepted)`` runs after each, on a synced state. The molecules of a batch are distinct, so each accepted move is written to its
        molecule at once (one scalar write in the one-coordinate mode, else a row copy).
        """
        Xb = self.batch_X
        assert Xb is not None
        st = self.state
        batch = self.batch
        pe, ke, nh, mh, mpe = st.pe, st.ke, st.nh, st.mh, st.mpe
        X, mX = st.X, st.minX
        buf = st.buffer
        kel = st.params.ke_loss_rate
        one = st.params.perturb_one
        cs, vs = self._step_c, self._step_v
        if st.pos + len(batch) + 3 > len(st.pool):
            st.need(len(batch) + 3)  # one draw per reaction, three for a decomposition
        pool, pos = st.pool, st.pos
        counts, accepted = st.counts, st.accepted
        for kind, i, j, r in batch:
            counts[kind] += 1
            if kind == _WALL:
                q = kel + (1.0 - kel) * pool[pos]
                pos += 1
                pn = fl[r]
                nh[i] += 1
                ok, ke_new, buf = on_wall_ineffective(pe[i], ke[i], pn, buf, q)
                if ok:
                    accepted[_WALL] += 1
                    pe[i] = pn
                    ke[i] = ke_new
                    if one:
                        X[i, cs[r]] = vs[r]
                    else:
                        X[i] = Xb[r]
                    if pn < mpe[i]:
                        mpe[i] = pn
                        mh[i] = nh[i]
                        mX[i] = Xb[r]
            elif kind == _INTER:
                d4 = pool[pos]
                pos += 1
                p1, p2 = fl[r], fl[r + 1]
                nh[i] += 1
                nh[j] += 1
                ok, k1, k2 = inter_ineffective(pe[i], ke[i], pe[j], ke[j], p1, p2, d4)
                if ok:
                    accepted[_INTER] += 1
                    pe[i], ke[i], pe[j], ke[j] = p1, k1, p2, k2
                    if one:
                        X[i, cs[r]] = vs[r]
                        X[j, cs[r + 1]] = vs[r + 1]
                    else:
                        X[i] = Xb[r]
                        X[j] = Xb[r + 1]
                    if p1 < mpe[i]:
                        mpe[i] = p1
                        mh[i] = nh[i]
                        mX[i] = Xb[r]
                    if p2 < mpe[j]:
                        mpe[j] = p2
                        mh[j] = nh[j]
                        mX[j] = Xb[r + 1]
            else:
                # Decomposition / synthesis close the batch (they change the population).
                st.pos = pos
                if kind == _DEC:
                    ok, buf = self._apply_decomposition(i, Xb, fl, r, buf)
                else:
                    ok = self._apply_synthesis(i, j, Xb, fl, r)
                pos = st.pos
                if ok:
                    accepted[kind] += 1
                st.note_size()
            st.n_reactions += 1
            if hook is not None:
                st.buffer = buf
                st.pos = pos
                hook(REACTIONS[kind], ok)
        st.pos = pos
        st.buffer = buf
        st.n_batches += 1
        self.batch = []
        self.batch_X = None

    def _apply_decomposition(self, i: int, Xb: F64, fl: list[float], r: int, buf: float) -> tuple[bool, float]:
        st = self.state
        d1, d2, d3 = st.uniform(), st.uniform(), st.uniform()
        p1, p2 = fl[r], fl[r + 1]
        out = decomposition(st.pe[i], st.ke[i], p1, p2, buf, d1, d2, d3)
        if not out.success:
            st.nh[i] += 1
            return False, buf
        if out.used_buffer:
            st.dec_buffer_used += 1
        st.set_molecule(i, Xb[r], p1, out.ke1)
        st.add_molecule(Xb[r + 1], p2, out.ke2)
        return True, out.buffer

    def _apply_synthesis(self, i: int, j: int, Xb: F64, fl: list[float], r: int) -> bool:
        st = self.state
        pn = fl[r]
        out = synthesis(st.pe[i], st.ke[i], st.pe[j], st.ke[j], pn)
        if not out.accepted:
            st.nh[i] += 1
            st.nh[j] += 1
            return False
        st.set_molecule(i, Xb[r], pn, out.ke)
        st.remove_molecule(j)
        return True
