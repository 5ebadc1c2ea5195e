"""The compiled event loop of one robot acting by a fixed policy (numba): the SimPy path's
events, in the same order, with the same arithmetic.

Every step here mirrors a function of the SimPy path and says which; :mod:`minisim.sim.kernel`
explains why the two give the same run and how that is tested. State lives in arrays
(:mod:`minisim.sim.kernel.layout`). The event queue is ordered as SimPy's ``(time, priority,
event id)``: ``seq`` grows with every event queued, in the order the SimPy path queues them
(events it queues that do nothing, this loop leaves out). The random streams are served in
blocks as :class:`minisim.rng.RandomBlocks` serves them (1024 variates of one kind, drawn
from the Generator when the last is used up): numba draws from a NumPy Generator exactly as
NumPy does and advances the same state, so a block drawn here is the block the SimPy path
draws.
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit

from minisim.model.spaces import N_ACTIONS
from minisim.sim.kernel import learners, rules
from minisim.sim.kernel.freshness import EXTRA, FOLDER, keep_fresh
from minisim.sim.kernel.layout import (
    ACTING,
    ASKED,
    B_END,
    B_RATE,
    B_START,
    BACK_AT,
    BEFORE,
    BEHAVIOUR,
    BLOCK,
    CHOICES,
    DECAY,
    DEFICIT,
    DUR_KIND,
    DURATION_BLOCK,
    END,
    EXECUTION,
    FAILED,
    FAILURE_MS,
    FEASIBLE,
    FIXED_MS,
    FULL,
    GAIN,
    HEAP_N,
    HELD,
    HOLD_MS,
    IDLE,
    IDLE_RATE,
    LEARNER_GEN,
    LEARNERS,
    LOSING,
    LOST,
    LOST_AT,
    MUSIC,
    MUSIC_ON,
    MUSIC_ON_MS,
    MUSIC_RESTART,
    N_FAILED,
    N_REWARDS,
    N_SMP,
    N_STEPS,
    NEED_MUSIC,
    NEED_USER,
    NEUMAIER,
    NEVER,
    NORMAL,
    NOW,
    OFF_AT,
    OVERFLOW,
    PAUSED,
    PERC,
    PERSON,
    POLICY,
    POS,
    PRESENT,
    R_A,
    R_DURATION,
    R_OUTCOME,
    R_S,
    R_S2,
    R_SAMPLES,
    R_T,
    RANDOM_AGENT,
    RANDOM_BURSTS,
    REWARD_C,
    REWARD_REST,
    REWARD_SUM,
    RUNNING,
    SENSOR,
    SEQ_BLOCK,
    SEQ_MODE,
    SLEEPING,
    STACK_N,
    START_MS,
    STARTED,
    STATE,
    STEP_CAP,
    SUCCESS,
    TICK_MS,
    TOKEN,
    TRUTH,
    TURN_ON_MUSIC,
    URGENT,
    WAKE,
    WARMUP_MS,
    R,
)
from minisim.sim.kernel.learners import select, update
from minisim.sim.kernel.rules import (
    add,
    decide,
    deficits,
    duration_of,
    needs_met,
    next_burst,
    no_burst_yet,
    pop,
    push,
    refill,
    reward,
    samples_upto,
    set_rate,
    sync,
    take,
    truly_gone,
)

# ------------------------------------------------------------------ the run, in one function

# What the loop still has to do, as a stack of (op, a, b): the SimPy path's calls, so that each
# rule is written once and no call passes the arrays and streams (each such call costs more
# than what it does). An op pushed before another runs after it and everything it pushes:
# what a Python function does after a call it makes.
OP_ENDED, OP_TAIL, OP_ACT, OP_IDLE = 0, 1, 2, 3
OP_MUSIC_ON, OP_MUSIC_SLEEP, OP_MUSIC_WAKE, OP_ON_MUSIC = 4, 5, 6, 7
OP_IF_RUNNING, OP_SET_TRUTH, OP_REFRESH, OP_STIMULUS, OP_CHECK_NEEDS = 8, 9, 10, 11, 12
OP_PRESENCE, OP_PERSON, OP_PERSON_NEXT, OP_PERSON_AT, OP_HELD, OP_QUEUE_IDLE = (
    13,
    14,
    15,
    16,
    17,
    18,
)
STACK = 64


@njit(cache=True, error_model="numpy", inline="always")
def call(ops, s, op, a, b, c):
    n = s[STACK_N]
    if n == STACK:
        s[OVERFLOW] = FULL
        return
    ops[n, 0] = op
    ops[n, 1] = a
    ops[n, 2] = b
    ops[n, 3] = c
    s[STACK_N] = n + 1


@njit(cache=True, error_model="numpy")
def run(s, f, p, q, heap, ops, blocks, gens, bursts, spans, people, until, learning):
    """Build the household's first events as build_household and RobotLife.start queue them
    (on the first call), then process every event before ``until`` (``env.run(until=...)``:
    no event at ``until`` can be URGENT and queued before, so none runs); the samples up to it
    last. ``learning``: the learners' tables and the records
    (:class:`~minisim.sim.kernel.learning.LearningWorld`), or None for a fixed policy: numba
    then prunes the learners' branches, so a fixed policy's loop is compiled without them.

    With learners, a full record stops the loop between two calls of the stack (``PAUSED``):
    everything it needs to go on is in the arrays, and the next call goes on from there."""
    event = np.empty(7, np.int64)
    learners = p[LEARNERS] if learning is not None else 0
    if not s[STARTED]:
        s[STARTED] = 1
        # The people's processes start (URGENT, at 0), each sensor looks (Sensor.set_noise),
        # then the life's first look (URGENT, at 0).
        for i in range(people.shape[0]):
            push(s, heap, 0, URGENT, PERSON, i, 0, 0)
        no_burst_yet(s, p)
        call(ops, s, OP_QUEUE_IDLE, 0, 0, 0)
        call(ops, s, OP_REFRESH, 1, 0, 0)
        call(ops, s, OP_REFRESH, 0, 0, 0)
    while not s[OVERFLOW]:
        if learning is not None and s[N_STEPS] == p[STEP_CAP]:  # full: drained, called again
            s[PAUSED] = 1
            return
        if s[STACK_N] == 0:
            # Nothing left of the last event's calls: the next event, if before the end.
            if s[HEAP_N] == 0 or heap[0, 0] >= until:
                break
            pop(s, heap, event)
            s[NOW] = event[0]
            kind = event[3]
            if kind == END:
                if event[4] == s[WAKE]:  # else a wake-up whose waiters were redirected
                    call(ops, s, OP_ENDED, 0, 0, 0)
            elif kind == SENSOR:
                if event[5] == s[TOKEN + event[4]]:  # else planned under an earlier truth
                    call(ops, s, OP_REFRESH, event[4], 0, 0)
            elif kind == PERSON:
                call(ops, s, OP_PERSON, event[4], 0, 0)
            elif kind == IDLE:
                call(ops, s, OP_IDLE, 0, 0, 0)
            elif kind == MUSIC:
                call(ops, s, OP_MUSIC_WAKE, 0, 0, 0)
            else:
                call(ops, s, OP_HELD, event[4], event[5], event[6])
            continue
        n = s[STACK_N] - 1
        s[STACK_N] = n
        op, a, b, c = ops[n, 0], ops[n, 1], ops[n, 2], ops[n, 3]
        t = s[NOW]

        if op == OP_ENDED:
            # RobotLife._ended: Robot.conclude's _end (the idle rates; a finished turn on music
            # switches the player on), then the rest of the step (OP_TAIL).
            sync(s, f, p, q)
            if not s[FEASIBLE]:
                outcome = FAILED
            else:
                outcome = LOST if s[LOSING] else SUCCESS
                s[RUNNING] = -1
                for i in range(4):
                    s[R + i] = p[IDLE_RATE + i]
                s[LOSING] = 0
            call(ops, s, OP_TAIL, outcome, 0, 0)
            if outcome == SUCCESS and s[BEHAVIOUR] == p[TURN_ON_MUSIC]:
                call(ops, s, OP_MUSIC_ON, 0, 0, 0)

        elif op == OP_TAIL:
            # Robot.conclude's decision, the step's reward into the tally, the next action.
            deficits(s, f, q, DEFICIT)
            dominant = decide(s, f, p, q)
            s2 = dominant * 4 + 2 * s[PERC] + s[PERC + 1]
            if learners or t >= p[WARMUP_MS]:
                if a == SUCCESS:
                    r = reward(
                        f, s[STATE] >> 2, (t - s[START_MS]) / 1000, p[REWARD_REST], p[NEUMAIER]
                    )
                else:
                    r = -1.0
                if t >= p[WARMUP_MS]:  # Tally.step's value
                    if a != SUCCESS:
                        s[N_FAILED] += 1
                    f[REWARD_SUM], f[REWARD_C] = add(f[REWARD_SUM], f[REWARD_C], r, p[NEUMAIER])
                    s[N_REWARDS] += 1
                if learning is not None:  # RobotLife._ended: the record, the updates
                    li, lf, lt, lk, lo, lc, _, fallen, rec_i, rec_f = learning
                    n = s[N_STEPS]
                    st, action = s[STATE], s[BEHAVIOUR]
                    rec_i[n, R_T] = t
                    rec_i[n, R_S] = st
                    rec_i[n, R_A] = action
                    rec_i[n, R_OUTCOME] = a
                    rec_i[n, R_DURATION] = t - s[START_MS]
                    rec_i[n, R_S2] = s2
                    rec_i[n, R_SAMPLES] = s[N_SMP]
                    rec_f[n, 0] = r
                    for j in range(learners):
                        gen = gens[LEARNER_GEN + j]
                        rec_f[n, 1 + j] = update(
                            s, blocks, gen, li, lf, lt, lk, lo, lc, fallen, j, st, action, r, s2
                        )
                    s[N_STEPS] = n + 1
            call(ops, s, OP_ACT, s2, 1, 0)

        elif op == OP_ACT:
            # FixedPolicy.select (or the random agent's), then Robot.begin; b: inline_failure.
            state = a
            if learning is not None:  # the acting learner's select
                li, lf, lt, lk, scratch = (
                    learning[0],
                    learning[1],
                    learning[2],
                    learning[3],
                    learning[6],
                )
                j = p[ACTING]
                gen = gens[LEARNER_GEN + j]
                action = select(s, blocks, gen, li, lf, lt, lk, scratch, j, state)
            elif p[RANDOM_AGENT]:  # RandomAgent.select
                if s[POS + CHOICES] == BLOCK:
                    refill(s, blocks, gens, CHOICES)
                action = min(int(take(s, blocks, CHOICES) * N_ACTIONS), N_ACTIONS - 1)
            else:
                action = p[POLICY + state]
            s[STATE] = state
            s[ASKED] |= 1 << state
            sync(s, f, p, q)
            s[START_MS] = t
            deficits(s, f, q, BEFORE)
            s[BEHAVIOUR] = action
            needy = p[NEED_USER + action] or p[NEED_MUSIC + action]
            feasible = (not needy) or needs_met(s, p, action)
            s[FEASIBLE] = 1 if feasible else 0
            if not feasible:
                over = t + p[FAILURE_MS]
                if b and over < until and (s[HEAP_N] == 0 or heap[0, 0] > over):
                    # comes_next: its end is the run's very next event before this advance's
                    # end (run_until's stop); end it now.
                    s[NOW] = over
                    call(ops, s, OP_ENDED, 0, 0, 0)
                else:
                    s[WAKE] += 1
                    push(s, heap, over, NORMAL, END, s[WAKE], 0, 0)
            else:
                kind = p[DUR_KIND + action]
                x = 0.0
                if kind != FIXED_MS:
                    blk = DURATION_BLOCK[kind]
                    if s[POS + blk] == BLOCK:
                        refill(s, blocks, gens, blk)
                    x = take(s, blocks, blk)
                d = duration_of(p, q, action, x)
                if d < 0:  # the SimPy path raises here: the error's code, and stop
                    s[OVERFLOW] = d
                    continue
                s[EXECUTION] += 1
                s[LOSING] = 0
                s[RUNNING] = action
                for i in range(4):
                    s[R + i] = p[B_RATE + 4 * action + i]
                s[WAKE] += 1
                push(s, heap, t + d, NORMAL, END, s[WAKE], 0, 0)

        elif op == OP_IDLE:
            # RobotLife._idle (D-3): tick by tick until a motivation passes the threshold.
            sync(s, f, p, q)
            deficits(s, f, q, DEFICIT)
            dominant = decide(s, f, p, q)
            if dominant < 0:
                push(s, heap, t + p[TICK_MS], NORMAL, IDLE, 0, 0, 0)
            else:
                call(ops, s, OP_ACT, dominant * 4 + 2 * s[PERC] + s[PERC + 1], 0, 0)

        elif op == OP_QUEUE_IDLE:  # RobotLife.start
            push(s, heap, 0, URGENT, IDLE, 0, 0, 0)

        elif op == OP_MUSIC_ON:
            # MusicPlayer.turn_on (D-7).
            if s[MUSIC_ON]:
                if p[MUSIC_RESTART]:
                    s[OFF_AT] = t + p[MUSIC_ON_MS]
            else:
                s[MUSIC_ON] = 1
                s[OFF_AT] = t + p[MUSIC_ON_MS]
                call(ops, s, OP_MUSIC_SLEEP, 0, 0, 0)
                call(ops, s, OP_ON_MUSIC, 1, 0, 0)

        elif op == OP_MUSIC_SLEEP:  # turn_on, after the switch: the player's wake-up
            if not s[SLEEPING]:
                s[SLEEPING] = 1
                push(s, heap, t, URGENT, MUSIC, 0, 0, 0)

        elif op == OP_MUSIC_WAKE:  # MusicPlayer._sleep
            if t < s[OFF_AT]:
                push(s, heap, s[OFF_AT], NORMAL, MUSIC, 0, 0, 0)
            else:
                s[SLEEPING] = 0
                s[MUSIC_ON] = 0
                call(ops, s, OP_ON_MUSIC, 0, 0, 0)

        elif op == OP_ON_MUSIC:  # Robot._on_music
            call(ops, s, OP_IF_RUNNING, 0, 0, 0)
            call(ops, s, OP_SET_TRUTH, 1, a, 0)

        elif op == OP_PRESENCE:  # Robot.on_presence (no person here has misses of their own)
            d = 1 if a else -1
            s[PRESENT] += d  # also who the detector can see: nobody has misses of their own
            call(ops, s, OP_IF_RUNNING, 0, 0, 0)
            call(ops, s, OP_SET_TRUTH, 0, 1 if s[PRESENT] > 0 else 0, 0)

        elif op == OP_IF_RUNNING:  # the hooks' last line: a running behaviour's needs
            if s[RUNNING] >= 0:
                call(ops, s, OP_CHECK_NEEDS, -1, 0, 0)

        elif op == OP_SET_TRUTH:  # Sensor.set_truth: the wake-up planned before does nothing
            if b != s[TRUTH + a]:
                s[TRUTH + a] = b
                s[TOKEN + a] += 1
                call(ops, s, OP_REFRESH, a, 0, 0)

        elif op == OP_REFRESH:
            # Sensor._refresh: what sensor a perceives now, and its next wake-up.
            k = 2 * a + (0 if s[TRUTH + a] else 1)  # misses while there, else false ones
            while s[B_END + k] <= t:  # RandomBursts.active: on to the burst covering or after t
                e1 = e2 = 0.0
                if p[SEQ_MODE + k] == RANDOM_BURSTS:
                    blk = SEQ_BLOCK + k
                    if s[POS + blk] == BLOCK:
                        refill(s, blocks, gens, blk)
                    e1 = take(s, blocks, blk)
                    if s[POS + blk] == BLOCK:
                        refill(s, blocks, gens, blk)
                    e2 = take(s, blocks, blk)
                next_burst(s, p, q, blocks, bursts, k, e1, e2)
            active = s[B_START + k] <= t
            perceived = 1 if (s[TRUTH + a] == 1) != active else 0
            nxt = s[B_END + k] if active else s[B_START + k]
            s[TOKEN + a] += 1
            if nxt != NEVER:
                push(s, heap, nxt, NORMAL, SENSOR, a, s[TOKEN + a], 0)
            if perceived != s[PERC + a]:
                s[PERC + a] = perceived
                call(ops, s, OP_STIMULUS, a, perceived, 0)

        elif op == OP_STIMULUS:  # Robot._set_stimulus
            if b:
                s[BACK_AT + a] = t
                set_rate(s, f, p, q, 4 + a, p[GAIN + a])
            else:
                s[LOST_AT + a] = t
                set_rate(s, f, p, q, 4 + a, p[DECAY + a])
            running = s[RUNNING]
            if running >= 0 and (p[NEED_USER + running] or p[NEED_MUSIC + running]):
                call(ops, s, OP_CHECK_NEEDS, a if (p[HOLD_MS] and not b) else -1, 0, 0)

        elif op == OP_CHECK_NEEDS:
            # Robot._check_needs (a: the sensor just lost, -1 for none), D-6 and D-19.
            running = s[RUNNING]
            if running < 0 or s[LOSING]:
                continue
            need_user, need_music = p[NEED_USER + running], p[NEED_MUSIC + running]
            if not (need_user or need_music):
                continue
            if p[HOLD_MS]:  # a needed sensor not perceiving is within its hold
                if not truly_gone(s, p, running):
                    if a >= 0 and (need_user if a == 0 else need_music):
                        push(s, heap, t + p[HOLD_MS], NORMAL, HELD, a, t, s[EXECUTION])
                    continue
            elif needs_met(s, p, running):
                continue
            s[LOSING] = 1  # Robot._lose: its end now (URGENT); its own wake-up does nothing
            s[WAKE] += 1
            push(s, heap, t, URGENT, END, s[WAKE], 0, 0)

        elif op == OP_HELD:
            # Robot._held_check(a: sensor, b: lost at, c: execution)
            if c != s[EXECUTION] or s[RUNNING] < 0 or s[LOSING]:
                continue
            if s[LOST_AT + a] != b:
                continue
            if s[PERC + a] and s[BACK_AT + a] < b + p[HOLD_MS]:
                continue
            s[LOSING] = 1
            s[WAKE] += 1
            push(s, heap, t, URGENT, END, s[WAKE], 0, 0)

        elif op == OP_PERSON:
            # person_process resumed: people[a] is (first span, end of spans, next span,
            # phase: 0 before its next span, 1 waiting to arrive, 2 waiting to leave).
            phase = people[a, 3]
            if phase == 1:
                people[a, 3] = 2
                call(ops, s, OP_PERSON_AT, a, spans[people[a, 2], 1], 0)
                call(ops, s, OP_PRESENCE, 1, 0, 0)
            elif phase == 2:
                people[a, 2] += 1
                call(ops, s, OP_PERSON_NEXT, a, 0, 0)
                call(ops, s, OP_PRESENCE, 0, 0, 0)
            else:
                call(ops, s, OP_PERSON_NEXT, a, 0, 0)

        elif op == OP_PERSON_NEXT:  # the process's loop: its next span, if any
            j = people[a, 2]
            if j >= people[a, 1]:
                people[a, 3] = 3  # the process ends
            elif spans[j, 0] > t:
                push(s, heap, spans[j, 0], NORMAL, PERSON, a, 0, 0)
                people[a, 3] = 1
            else:
                people[a, 3] = 2
                call(ops, s, OP_PERSON_AT, a, spans[j, 1], 0)
                call(ops, s, OP_PRESENCE, 1, 0, 0)

        elif op == OP_PERSON_AT:  # the process's timeout, made after the hook's calls
            push(s, heap, b, NORMAL, PERSON, a, 0, 0)

    s[PAUSED] = 0
    samples_upto(s, f, p, q, until - 1)


# numba would load run() compiled from earlier rules of another file: see freshness.py.
keep_fresh([sys.modules[__name__], learners, rules], FOLDER, *EXTRA)
