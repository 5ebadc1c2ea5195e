"""Scenario files: TOML in, one frozen :class:`minisim.model.config.Scenario` out.

A scenario states only what differs from docs/model.md; every omitted key keeps the default of the
matching record in :mod:`minisim.model.config` (the single home of Tables 1-2 and the D-n
defaults), so
partial tables such as ``[model.drives.boredom] drift = 0.5`` merge onto the defaults via
``attrs.evolve``; a scenario may also ``extends`` another file and state only what it changes.
The format is documented key by key in ``scenarios/README.md``.

The file is checked by a small hand-written walker rather than cattrs: the format has its own
spellings (``"1h30m"``, ``"22:30-06:45"``, ``"1/n"``, drives by name rather than by position) and
merges onto defaults, and the walker collects *every* problem with its key path
(``person[1].visits[0]``) so a user fixes a file in one pass instead of one error at a time.

Modules, by concern: :mod:`.errors` and :mod:`.checker` (shared with sweep files),
:mod:`.toml_text` (reading TOML safely), :mod:`.convert` (value converters), one module per
section (:mod:`.model`, :mod:`.learning`, :mod:`.people`, :mod:`.records`, :mod:`.top`),
:mod:`.overrides` (dotted paths, ``--set``), :mod:`.extends` and :mod:`.loading`.
"""

from minisim.scenario.errors import Issue, ScenarioError
from minisim.scenario.loading import load_scenario, parse_scenario
from minisim.scenario.overrides import Origin, format_set, parse_set

__all__ = [
    "Issue",
    "Origin",
    "ScenarioError",
    "format_set",
    "load_scenario",
    "parse_scenario",
    "parse_set",
]
