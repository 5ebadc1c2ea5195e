"""The robot's fixed vocabulary: drives, motivations, behaviours and the 16 perceived states.

These are the paper's names (Tables 1-2, §IV-B); their *order* is the integer encoding used by the
learners, the summary and the traces. Model parameters (rates, effects...) are not here: they are
scenario data with docs/model.md's defaults in :mod:`minisim.model.config`.
"""

from __future__ import annotations

MOTIVATIONS: tuple[str, ...] = ("rest", "play", "socialise", "learn")
DRIVES: tuple[str, ...] = ("tiredness", "boredom", "social", "knowledge")
STIMULI: tuple[str, ...] = ("user", "music")
BEHAVIOURS: tuple[str, ...] = (
    "sleep",
    "wait",
    "dance",
    "play_game",
    "talk_alone",
    "talk_with_user",
    "search_information",
    "turn_on_music",
)
N_STATES = len(MOTIVATIONS) * 2 * 2
N_ACTIONS = len(BEHAVIOURS)
#: Short names of the behaviours whose full names are long, for policy tables and figures that
#: must fit 80 columns (each spells them out in its legend): the same in every command.
SHORT_NAMES: dict[str, str] = {
    "play_game": "game",
    "talk_alone": "talk",
    "talk_with_user": "chat",
    "search_information": "search",
    "turn_on_music": "music",
}


def encode_state(motivation: int, user: bool, music: bool) -> int:
    """Index of (dominant motivation, user perceived, music perceived): m*4 + user*2 + music."""
    return motivation * 4 + (2 if user else 0) + (1 if music else 0)


def decode_state(state: int) -> tuple[int, bool, bool]:
    """Inverse of :func:`encode_state`."""
    return state // 4, bool(state & 2), bool(state & 1)


def state_label(state: int) -> str:
    """``"rest|present|on"``-style label used as the summary's policy keys."""
    m, user, music = decode_state(state)
    return f"{MOTIVATIONS[m]}|{'present' if user else 'absent'}|{'on' if music else 'off'}"


STATE_LABELS: tuple[str, ...] = tuple(state_label(s) for s in range(N_STATES))


def _paper_action(state: int) -> str:
    m, user, music = decode_state(state)
    name = MOTIVATIONS[m]
    if name == "rest":
        return "sleep"
    if name == "play":
        if user:
            return "play_game"
        return "dance" if music else "turn_on_music"
    if name == "socialise":
        # §VI-B prints "talk alone if any user is present"; read as "absent" (docs/model.md §9).
        return "talk_with_user" if user else "talk_alone"
    return "search_information"


#: The paper's optimal policy (Fig. 7, §VI-B; docs/model.md §9), as behaviour indices per state.
PAPER_POLICY: tuple[int, ...] = tuple(BEHAVIOURS.index(_paper_action(s)) for s in range(N_STATES))

#: The three learners of the paper, in the summary's order.
LEARNER_IDS: tuple[str, ...] = ("q_learning", "q_lambda", "dyna_q_plus")
