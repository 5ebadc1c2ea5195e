"""Reading a Foxglove layout, for the layout tests (test_trace_layout*.py): the panels of each
tab, the message paths each panel reads, and such a path resolved on a decoded message."""

from __future__ import annotations


def _leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict), node
    assert node.get("direction") in ("row", "column"), node
    split = node.get("splitPercentage", 50)
    assert isinstance(split, int | float) and 0 < split < 100, node
    return _leaves(node["first"]) + _leaves(node["second"])


def _tabs(layout: dict) -> dict[str, list[str]]:
    """Tab title -> the panel ids in it (the layout is one Tab panel)."""
    assert isinstance(layout["layout"], str) and layout["layout"].startswith("Tab!")
    tab = layout["configById"][layout["layout"]]
    return {t["title"]: _leaves(t["layout"]) for t in tab["tabs"]}


def _panel_paths(panel_id: str, config: dict) -> list[str]:
    """The message paths (or topics) a panel reads."""
    kind = panel_id.split("!")[0]
    if kind in ("Plot", "StateTransitions"):
        assert config["paths"], panel_id
        for path in config["paths"]:
            assert path["timestampMethod"] == "receiveTime", panel_id
            assert path.get("enabled", True) is True, panel_id
        return [path["value"] for path in config["paths"]]
    if kind == "Table":
        return [config["topicPath"]]
    return []


def _layout_paths(layout: dict) -> list[tuple[str, str]]:
    return [
        (panel_id, ref)
        for panel_id, config in layout["configById"].items()
        for ref in _panel_paths(panel_id, config)
    ]


def _resolve(message: dict, field_path: str) -> list:
    """A plain `.a.b` message path on a decoded message ([] where a field is missing); `a[:].b`
    gives one list: the field of every item of the array."""
    if "[:]." in field_path:
        array, _, field = field_path.partition("[:].")
        items = message.get(array)
        if not isinstance(items, list) or any(field not in item for item in items):
            return []
        return [[item[field] for item in items]]
    value = message
    for name in field_path.split("."):
        if not isinstance(value, dict) or name not in value:
            return []
        value = value[name]
    return [value]
