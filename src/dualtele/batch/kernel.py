"""The batched lock-step loop, compiled: many runs of the three nodes, each over all its ticks,
on the same kernels as the single-run loop (nodes/master.py `master_tick`, nodes/slave.py
`slave_tick`, devices/plant.py `plant_advance`, safety/divergence.py `row_beyond`).

Per tick k (t = k Ts), for each node in the order m1, m2, slave — as runtime/lockstep.py and
runtime/loop.py `NodeLoop.step` do it:

1. *poll*: from each peer, the message it sent at tick j = k - D is released (D = max(1,
   ceil(d / Ts)) ticks: published at the end of tick j, held d after its arrival stamp j Ts);
   one per tick, newest seq wins, so it becomes the received block [seq = j + 1, payload] unless
   a value lies beyond the receiver's `safety.max_*` limit (messages/validate.py `admit`:
   dropped, counted, the block keeps the older message). The payloads travel as float64
   vectors through a per-sender ring of sent blocks instead of as bytes: the same values.
2. *guard* (safety/guard.py, watchdog.py, ramp.py): a peer is lost (for good) when nothing
   of it has been accepted `first_message_timeout` after t = 0, else stale when its newest
   arrival (stamp (k - 1) Ts: every node publishes every tick) or its newest accepted release
   is older than `stale_gap`; the node is safe while any peer is lost or stale; the
   engagement g ramps up by Ts / ramp_in from 0 at the start, down by Ts / ramp_out while safe.
3. *tick*: the node's kernel on its signal vector; the slave holds where it went safe (and at
   its first tick); the command goes to the device.
4. *publish*: the sent block into the node's ring (read D >= 1 ticks later).
5. *record* every `decimate`-th tick, and the divergence check on that row.
6. *advance* the device (plant, sensors; the noise row of this tick).

A run ends after the tick at which a node's recorded row left the limits (every node has
stepped that tick), or after the tick at which a node had had a lost peer for `lost_hold`,
or, with `safety.on_stale: stop`, had been stale for `lost_hold`. Nothing else is modelled:
no liveliness (lock-step has none), no malformed message, no jitter (the packing refuses what
it does not cover, batch/pack.py).

Arrays: per run r and node n (0 m1, 1 m2, 2 slave) the node's and the device's vectors as
the single-run objects hold them (`P`, `S`, ...), padded to the widest; ragged per-run data
(operator intent, noise rows, recordings) in flat arrays with offsets. A run's rings of sent
blocks live in the kernel, `max(D) + 1` ticks deep.
"""

from __future__ import annotations

import numba
import numpy as np

from dualtele.devices.plant import plant_advance
from dualtele.jit import kernel
from dualtele.nodes.master import master_tick
from dualtele.nodes.slave import slave_tick
from dualtele.safety.divergence import row_beyond

# per-run integers (IR)
R_TICKS, R_TS_NS, R_DEC, R_GAP_NS, R_HOLD_NS, R_STOP_STALE, R_RING, R_FIRST_NS = range(8)
N_IR = 8
# per-run results (RES): ticks, rows, the node that diverged / stopped, why it stopped (STOP_*)
X_TICKS, X_ROWS, X_DIV_NODE, X_STOP_NODE, X_STOP_KIND = range(5)
N_RES = 5
STOP_STALE, STOP_LOST = 0, 1
# per-run, per-node counters (CNT): safe episodes, safe ticks, limited ticks, then per peer
# (in topology.peers order) messages accepted and dropped
C_EPISODES, C_SAFE_TICKS, C_LIMITED, C_ACCEPTED, C_DROPPED = 0, 1, 2, 3, 4
N_CNT = 7
# per-node tables (TAB): sent block start and size, command column, saturated column, then
# per peer its node and its rx seq column
T_SENT0, T_NSENT, T_CMD, T_SAT, T_PEER, T_RXSEQ = 0, 1, 2, 3, 4, 6
N_TAB = 8


@kernel
def run_one(r, tab, ix, cidx, ir, dl, dns, ud, p, s, ncoef, nterms, obs, tr, row, dcoef, dp, lp, st, tm, cmd,
            intent_off, intent_len, rest, exo, noise_off, noise_len, noise, mlim, clim, rcols, rncol, out_off, out, res,
            cnt):
    """Every tick of run r (see the module's docstring): the recorded columns rcols[r, n,
    :rncol[r, n]] of each node's vector, row after row, into out[out_off[r, n]:], the counters into
    cnt[r], the outcome into res[r], each node's last vector into row[r]. The run is stepped
    in copies of its own state (runs on other threads write next to it)."""
    P, S, NCOEF, NTERMS = p[r].copy(), s[r].copy(), ncoef[r].copy(), nterms[r].copy()
    OBS, TR, ROW, DCOEF = obs[r].copy(), tr[r].copy(), row[r].copy(), dcoef[r].copy()
    DP, LP, ST, TM, CMD = dp[r].copy(), lp[r].copy(), st[r].copy(), tm[r].copy(), cmd[r].copy()
    IX, CIDX, CLIM, RCOLS = ix.copy(), cidx.copy(), clim[r].copy(), rcols[r].copy()
    c_run = np.zeros(cnt.shape[1:], np.int64)
    n_ticks, ts_ns, dec = ir[r, R_TICKS], ir[r, R_TS_NS], ir[r, R_DEC]
    gap_ns, hold_ns, stop_stale = ir[r, R_GAP_NS], ir[r, R_HOLD_NS], ir[r, R_STOP_STALE] > 0
    first_ns = ir[r, R_FIRST_NS]
    nring = ir[r, R_RING]
    RING = np.zeros((3 * nring, mlim.shape[2]))   # the sent blocks of the last nring ticks, per node
    ni_max, nz_max = intent_len[r].max(), noise_len[r].max()
    REST, EXO, NOISE = np.zeros((3, ni_max, 2)), np.zeros((3, ni_max, 2)), np.zeros((3, nz_max, 6))
    for n in range(3):
        i0, ni, z0, nz = intent_off[r, n], intent_len[r, n], noise_off[r, n], noise_len[r, n]
        REST[n, :ni] = rest[i0:i0 + ni]
        EXO[n, :ni] = exo[i0:i0 + ni]
        NOISE[n, :nz] = noise[z0:z0 + nz]
    g = np.zeros(3)
    safe = np.zeros(3, np.bool_)
    last_rel = np.full((3, 2), -1, np.int64)        # newest accepted release per (node, peer); -1: none
    stale_since = np.full(3, -1, np.int64)
    lost = np.zeros((3, 2), np.bool_)               # per (node, peer): never heard within first_ns (sticky)
    lost_since = np.full(3, -1, np.int64)
    nrec = 0
    div_node = -1
    stop_node = -1
    stop_kind = -1
    k = 0
    slot = 0                                        # k mod nring
    rec_phase = 0                                   # k mod dec
    for k in range(n_ticks + 1):
        t_ns = k * ts_ns
        t = t_ns * 1e-9
        arrival = (k - 1) * ts_ns if k > 0 else 0   # before any arrival the run's start counts
        for n in range(3):
            rw = ROW[n]
            for q in range(2):                      # 1. poll
                j = k - dl[r, n, q]
                if j < 0:
                    continue
                pe = tab[n, T_PEER + q]
                js = slot - dl[r, n, q]              # j mod nring (dl < nring)
                h = RING[pe * nring + (js + nring if js < 0 else js)]
                ok = True
                for i in range(tab[pe, T_NSENT]):
                    if not abs(h[i]) <= mlim[r, pe, i]:
                        ok = False
                        break
                if ok:
                    c = tab[n, T_RXSEQ + q]
                    rw[c] = j + 1
                    for i in range(tab[pe, T_NSENT]):
                        rw[c + 1 + i] = h[i]
                    last_rel[n, q] = j * ts_ns + dns[r, n, q]
                    c_run[n, C_ACCEPTED + 2 * q] += 1
                else:
                    c_run[n, C_DROPPED + 2 * q] += 1
            was = safe[n]                           # 2. guard
            stale = False
            any_lost = False
            for q in range(2):
                if last_rel[n, q] < 0 and t_ns > first_ns:
                    lost[n, q] = True
                if lost[n, q]:
                    any_lost = True
                    continue
                gap_out = t_ns - last_rel[n, q] if last_rel[n, q] >= 0 else 0
                if t_ns - arrival > gap_ns or gap_out > gap_ns:
                    stale = True
            bad = stale or any_lost
            safe[n] = bad
            if any_lost:
                if lost_since[n] < 0:
                    lost_since[n] = t_ns
            else:
                lost_since[n] = -1
            if stale:
                if stale_since[n] < 0:
                    stale_since[n] = t_ns
            else:
                stale_since[n] = -1
            if bad:
                if not was:
                    c_run[n, C_EPISODES] += 1
                c_run[n, C_SAFE_TICKS] += 1
                g[n] = max(0.0, g[n] - ud[r, n, 1])
            else:
                g[n] = min(1.0, g[n] + ud[r, n, 0])
            if n < 2:                               # 3. tick
                master_tick(P[n], S[n], NCOEF[n], NTERMS[n], IX[n], OBS[n], TR[n], rw, t, g[n], bad)
            else:
                slave_tick(P[n], S[n], NCOEF[n], NTERMS[n], IX[n], OBS[n], TR[n], rw, t, g[n], bad,
                           (bad and not was) or k == 0)
            cc = tab[n, T_CMD]
            CMD[n, 0] = rw[cc]
            CMD[n, 1] = rw[cc + 1]
            if rw[tab[n, T_SAT]] > 0.0:
                c_run[n, C_LIMITED] += 1
            h = RING[n * nring + slot]              # 4. publish
            s0 = tab[n, T_SENT0]
            for i in range(tab[n, T_NSENT]):
                h[i] = rw[s0 + i]
            if rec_phase == 0:                      # 5. record, check
                nc = rncol[r, n]
                o = out_off[r, n] + nrec * nc
                for i in range(nc):
                    out[o + i] = rw[RCOLS[n, i]]
                if row_beyond(rw, CIDX[n], CLIM[n]) != -1 and div_node < 0:     # (padding: 0 <= inf)
                    div_node = n
            ni = intent_len[r, n]                   # 6. advance
            plant_advance(DCOEF[n], DP[n], LP[n], ST[n], TM[n], CMD[n], REST[n, :ni], EXO[n, :ni], k,
                          NOISE[n, min(k, noise_len[r, n] - 1)], OBS[n], TR[n])
        if rec_phase == 0:
            nrec += 1
        rec_phase = rec_phase + 1 if rec_phase + 1 < dec else 0
        slot = slot + 1 if slot + 1 < nring else 0
        if div_node >= 0:
            break
        for n in range(3):                          # as SafetyGuard.stop_reason, node by node
            if lost_since[n] >= 0 and t_ns - lost_since[n] >= hold_ns:
                stop_node, stop_kind = n, STOP_LOST
                break
            if stop_stale and stale_since[n] >= 0 and t_ns - stale_since[n] >= hold_ns:
                stop_node, stop_kind = n, STOP_STALE
                break
        if stop_node >= 0:
            break
    cnt[r] = c_run
    row[r] = ROW
    res[r, X_TICKS] = k + 1
    res[r, X_ROWS] = nrec
    res[r, X_DIV_NODE] = div_node
    res[r, X_STOP_NODE] = stop_node
    res[r, X_STOP_KIND] = stop_kind


@kernel(parallel=True, nogil=True)
def run_buckets(order, starts, tab, ix, cidx, ir, dl, dns, ud, p, s, ncoef, nterms, obs, tr, row, dcoef, dp, lp,
                st, tm, cmd, intent_off, intent_len, rest, exo, noise_off, noise_len, noise, mlim, clim, rcols, rncol,
                out_off, out, res, cnt):
    """The runs order[starts[b]:starts[b + 1]] of each bucket b in turn, the buckets spread
    over numba's threads (one bucket per thread, balanced by the caller); the caller's thread
    does not hold the interpreter lock meanwhile."""
    for b in numba.prange(starts.shape[0] - 1):
        for i in range(starts[b], starts[b + 1]):
            run_one(order[i], tab, ix, cidx, ir, dl, dns, ud, p, s, ncoef, nterms, obs, tr, row, dcoef, dp, lp,
                    st, tm, cmd, intent_off, intent_len, rest, exo, noise_off, noise_len, noise, mlim, clim, rcols,
                    rncol, out_off, out, res, cnt)
