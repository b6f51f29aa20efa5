"""A fleet file's firmware parameters against a Crazyflie's parameter table: which it has, which
it can write, and the text cflib's ``set_value`` parses for each."""

from __future__ import annotations

_INT_TYPES = {"<b", "<B", "<h", "<H", "<i", "<I", "<q", "<Q"}


def param_text(value: object, pytype: str | None) -> str:
    """``value`` as the text cflib's ``set_value`` parses for a parameter of ``pytype``."""
    if pytype in _INT_TYPES and isinstance(value, float) and value.is_integer():
        return str(int(value))  # 2.0 in a fleet file, for a uint8 parameter: "2"
    return str(value)


def param_check(cf, params: dict[str, object]) -> tuple[dict[str, str], list[str]]:
    """The fleet's parameters against the drone's parameter table (after connecting).

    Returns:
        ``(types, problems)``: each parameter's type as cflib has it, and one line per name
        the firmware does not have, cannot write, or cannot hold (a fraction for an integer).
    """
    from cflib.crazyflie.param import ParamTocElement  # the deploy extra

    types, problems = {}, []
    missing = []
    for name, value in params.items():
        el = cf.param.toc.get_element_by_complete_name(name)
        if el is None:
            missing.append(name)
            continue
        types[name] = el.pytype
        if el.access == ParamTocElement.RO_ACCESS:
            problems.append(f"{name} is read-only")
        elif el.pytype in _INT_TYPES and not (
            isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        ):
            problems.append(f"{name} is an integer in the firmware, got {value!r}")
    if missing:
        problems.insert(0, "not in its parameter table: " + ", ".join(sorted(missing)))
    return types, problems
