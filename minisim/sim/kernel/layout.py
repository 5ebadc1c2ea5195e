"""Where the compiled loop keeps what, and the codes it uses: the slots of its state and
parameter arrays, the kinds of event and the duration and burst codes (numba functions cannot
share scalars, so state lives in arrays indexed by these names; numba reads them as
constants).

- ``s`` (int64): the clock (values at tick ``TICK``, rates, bounds), the sensors, the music
  player, the behaviour under way, the life's state and action, the tallies' counts;
- ``f`` (float64): the deficits at the behaviour's start and now, the value's running sums;
- ``p`` (int64) and ``q`` (float64): the model's parameters, read only;
- ``heap`` (int64 rows ``time, priority, seq, kind, a, b, c``): the event queue;
- ``blocks`` (float64, one row per block): the random streams' current blocks.
"""

FIXED = 1_000_000
NEVER = 1 << 62
#: A behaviour's duration at most (ms): beyond any run's end (a finite duration too long for
#: int64 is kept as this, to end after the run as the SimPy path's Python integer does).
LONGEST = 1 << 61
#: Why the loop stopped short: its queue or stack full (the run falls back to SimPy), or a
#: duration the SimPy path cannot draw (``math.exp`` out of range, an infinite duration
#: rounded): the run raises what the SimPy path raises.
FULL, EXP_RANGE, INFINITE = 1, -1, -2
BLOCK = 1024
URGENT, NORMAL = 0, 1
SUCCESS, FAILED, LOST = 0, 1, 2

# Event kinds.
PERSON, SENSOR, IDLE, END, MUSIC, HELD = 0, 1, 2, 3, 4, 5

# Slots of s.
NOW, TICK, SEQ, HEAP_N = 0, 1, 2, 3
V, R, LO, HI = 4, 10, 16, 22  # six each: drives 0-3, stimuli 4-5
DOM, PRESENT = 28, 29  # 30 unused (no person here has misses of their own: seen is present)
TRUTH, PERC, TOKEN = 31, 33, 35  # two each: user, music
B_START, B_END, B_INDEX = 37, 41, 45  # four each: user miss, user false, music miss, music false
MUSIC_ON, OFF_AT, SLEEPING = 49, 50, 51
RUNNING, BEHAVIOUR, FEASIBLE, START_MS, LOSING, EXECUTION, WAKE = 52, 53, 54, 55, 56, 57, 58
LOST_AT, BACK_AT = 59, 61  # two each
STATE, ASKED = 63, 65  # 64 unused (the action is the policy's, read where it is chosen)
NEXT_SAMPLE, N_SAMPLES, N_REWARDS, N_FAILED = 66, 67, 68, 69
OVERFLOW, STACK_N = 70, 71  # OVERFLOW: why the loop stopped short (FULL, EXP_RANGE, INFINITE)
STARTED, PAUSED = 72, 73  # the first events queued; stopped with a full record (learning)
N_STEPS, N_SMP = 74, 75  # steps and samples recorded since the last drain (learning)
NEXT_TAIL, N_TAIL = 76, 77  # an extra sampler's next instant (NEVER: none), its records
POS = 78  # one per block (N_BLOCKS): the blocks' next index

# Slots of f.
BEFORE, DEFICIT = 0, 4
SAMPLE_SUM, SAMPLE_C, REWARD_SUM, REWARD_C = 8, 9, 10, 11
N_FLOATS = 12
F_SMP = N_FLOATS  # learning: the wellbeing samples recorded since the last drain

# Slots of p.
TICK_MS, END_MS, WARMUP_MS, SAMPLE_MS, FAILURE_MS, HOLD_MS = 0, 1, 2, 3, 4, 5
MUSIC_ON_MS, MUSIC_RESTART, NEED_TRUTH, HYSTERESIS, REWARD_REST, NEUMAIER = 6, 7, 8, 9, 10, 11
TURN_ON_MUSIC, SCALED = 12, 13
IDLE_RATE, GAIN, DECAY = 14, 18, 20  # four, two, two
B_RATE = 22  # 8 x 4
NEED_USER, NEED_MUSIC, DUR_KIND = 54, 62, 70  # eight each
POLICY = 78  # sixteen
SEQ_MODE, SEQ_OFFSET = 94, 98  # four each
BOOST_USER, BOOST_MUSIC = 102, 106  # four each: 1 if the stimulus boosts the motivation
RANDOM_AGENT = 110  # 1: no policy, a behaviour drawn at random at every decision (D-22)
LEARNERS, ACTING = 111, 112  # learners in the world (0: a fixed policy), the one that acts
STEP_CAP, SMP_CAP = 113, 114  # the records' capacities
TAIL_EVERY, TAIL_AT, TAIL_CAP = 115, 116, 117  # an extra sampler: period, where in f, room
N_PARAMS = 118

# Slots of q.
IDEAL, DIVISOR, THRESHOLD = 0, 4, 8
DUR_A, DUR_B, DUR_SCALE = 9, 17, 25  # eight each: (median, sigma), (low, span) or (mean, -)
GAP_MEAN, BURST_MEAN = 26, 30  # four each
N_FPARAMS = 34

# Duration kinds and burst modes.
LOGNORMAL, UNIFORM, FIXED_MS, EXPONENTIAL = 0, 1, 2, 3
NO_BURSTS, RANDOM_BURSTS, TABLE_BURSTS = 0, 1, 2
# Blocks: the durations' normals, uniforms and exponentials, each burst sequence's
# exponentials, the random agent's uniforms; and the Generator each is drawn from (the
# durations', the four sequences', the agent's).
NORMALS, UNIFORMS, EXPONENTIALS, SEQ_BLOCK, CHOICES = 0, 1, 2, 3, 7
#: Learners a learning world holds at most (a run with more in one world falls back to SimPy),
#: and their blocks: learner j's uniforms at LEARNER_BLOCK + 2j, its normals next, both drawn
#: from Generator LEARNER_GEN + j.
MAXL = 8
LEARNER_BLOCK, LEARNER_GEN = 8, 6
N_BLOCKS = LEARNER_BLOCK + 2 * MAXL
BLOCK_GEN = (0, 0, 0, 1, 2, 3, 4, 5)
N_SLOTS = POS + N_BLOCKS
#: The block each duration kind draws from (LOGNORMAL, UNIFORM, FIXED_MS, EXPONENTIAL).
DURATION_BLOCK = (NORMALS, UNIFORMS, -1, EXPONENTIALS)

# Learners (:mod:`minisim.sim.kernel.learners`): per learner j, rows of
# ``li`` (int64) and ``lf`` (float64), and tables ``lt`` (float64) and ``lk`` (int64) of one
# entry per pair k = s * 8 + a (the per-state rows use the first 16).
L_KIND, L_EXPLORE, L_INVERSE, L_COUNT_PLANNING, L_PLAN_STEPS, L_MIN_SAMPLES = 0, 1, 2, 3, 4, 5
L_REAL, L_PLANNING, L_LIVE_N, L_PLAN_N, L_MODEL_STEPS = 6, 7, 8, 9, 10
N_LI = 11
F_GAMMA, F_DECAY, F_ALPHA, F_T0, F_DR, F_TMIN, F_EPSILON, F_KAPPA = 0, 1, 2, 3, 4, 5, 6, 7
N_LF = 8
T_Q, T_ALPHA, T_TRACE, T_MEAN, T_STD, T_M2, T_SAMPLES, T_ROWMAX = 0, 1, 2, 3, 4, 5, 6, 7
N_LT = 8
K_COUNT, K_LIVE, K_TRACED, K_SAMPLES, K_OUTS_N, K_LAST, K_PLAN, K_VISITS = 0, 1, 2, 3, 4, 5, 6, 7
N_LK = 8
#: Next states a pair can lead to: the 16 states and the terminal one.
N_OUTCOMES = 17
Q_LEARNING, Q_LAMBDA, DYNA_Q_PLUS = 0, 1, 2
BOLTZMANN, EPSILON_GREEDY = 0, 1
#: A step's record: its end, state, action, outcome, duration, next state, and the samples
#: recorded before it; its floats: the reward, then Q(s, a) after each learner's update.
R_T, R_S, R_A, R_OUTCOME, R_DURATION, R_S2, R_SAMPLES = 0, 1, 2, 3, 4, 5, 6
N_RI = 7
