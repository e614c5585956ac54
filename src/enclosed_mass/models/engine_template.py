"""A commented engine-file template to fill in (``enclosed-mass engine-template``).

The template holds what an estimate needs (geometry, IVC, EVO, gas, boundary) with typical
values of the kind of engine, the ignition (it ends the compression window), and the fields the
virtual engine needs as comments with their defaults (:data:`enclosed_mass.models.description.ASSUMED_DEFAULTS`:
left out, they default and are listed as assumed). It loads as it is
(:func:`enclosed_mass.models.description.load_engine`), so a user edits values, not structure.
"""

from __future__ import annotations

from pathlib import Path

from .description import _SCHEMA

__all__ = ["TEMPLATE_KINDS", "engine_template", "write_engine_template"]

# typical values per kind (edge units); every one is a placeholder to replace with the engine's own
TEMPLATE_KINDS = {
    "si": dict(title="spark-ignition, port injection", bore=86.0, stroke=86.0, rod=143.0, cr=10.5, ivc=-130.0,
               evo=130.0, ignition=-20.0, cv=820.0, charge="premixed", lam=1.0, p_in=1.0, t_in=305.0,
               p_ex=1.05, t_ex=900.0, ignition_note="spark timing"),
    "ci": dict(title="compression-ignition (diesel), direct injection", bore=86.0, stroke=75.0, rod=118.0, cr=17.5,
               ivc=-140.0, evo=130.0, ignition=-8.0, cv=718.0, charge="air", lam=2.0, p_in=1.0, t_in=305.0,
               p_ex=1.05, t_ex=700.0, ignition_note="start of injection"),
    "hcci": dict(title="homogeneous-charge compression ignition", bore=86.0, stroke=86.0, rod=143.0, cr=14.0,
                 ivc=-140.0, evo=130.0, ignition=-15.0, cv=760.0, charge="premixed", lam=3.0, p_in=1.0,
                 t_in=330.0, p_ex=1.05, t_ex=650.0, ignition_note="before the earliest auto-ignition"),
}


def _defaults(section: str) -> list[str]:
    """Commented lines of the assumed defaults of one table."""
    lines = []
    for f in _SCHEMA[section]:
        if f.assumed:
            value = f"{f.default:g}" if f.kind is not int else str(f.default)
            lines.append(f"# {f.key} = {value}".ljust(40) + f"# [{f.unit}] default when left out (assumed)")
    return lines


def engine_template(kind: str = "si", name: str = "my-engine") -> str:
    """The text of a commented engine file of ``kind`` (one of :data:`TEMPLATE_KINDS`).

    Raises
    ------
    ValueError
        Unknown kind.
    """
    if kind not in TEMPLATE_KINDS:
        raise ValueError(f"kind {kind!r}; accepted {list(TEMPLATE_KINDS)}")
    k = TEMPLATE_KINDS[kind]
    intake = [line for line in _defaults("valves.intake")]
    exhaust = [line for line in _defaults("valves.exhaust")]
    combustion = [line for line in _defaults("combustion") if not line.startswith("# ignition_deg")]
    text = f"""# Engine file template: {k['title']} (enclosed-mass engine-template --kind {kind}).
# Replace every value with your engine's. Units are in the key names; angles are crank-angle
# degrees with firing TDC at 0 (IVC and ignition negative, EVO positive). Docs: docs/engine-files.md.
#
# An estimate needs [geometry], the intake valve closing (IVC), the exhaust valve opening (EVO),
# [gas] and [boundary]. The commented fields default when left out and are listed as assumed;
# 'enclosed-mass simulate' (the virtual engine) needs them all: uncomment and fill them in for it.

[engine]
name = "{name}"
source = ""                             # where the values come from (data sheet, drawing, ...)
assumed = []                            # fields you guessed, e.g. ["geometry.rod_mm"]

[geometry]                              # REQUIRED
bore_mm = {k['bore']:g}
stroke_mm = {k['stroke']:g}
rod_mm = {k['rod']:g}                          # connecting rod, centre to centre
compression_ratio = {k['cr']:g}
cylinders = 1

[valves.intake]
closes_deg = {k['ivc']:g}                     # REQUIRED: IVC, where the closed-valve window starts
""" + "\n".join(intake) + f"""

[valves.exhaust]
opens_deg = {k['evo']:g}                      # REQUIRED: EVO, where the closed-valve window ends
""" + "\n".join(exhaust) + f"""

[combustion]
ignition_deg = {k['ignition']:g}                    # {k['ignition_note']}: ends the compression window (default -30)
""" + "\n".join(combustion) + """

# [heat_transfer]                       # wall heat (Woschni); k1, k0: the reduced law of hgo
""" + "\n".join(_defaults("heat_transfer")) + """
# [heat_transfer.woschni]               # Woschni's (1967) original constants
""" + "\n".join(_defaults("heat_transfer.woschni")) + f"""

[gas]                                   # REQUIRED
model = "constant"                      # or "variable" (NASA polynomials)
r_J_per_kgK = 287.0
cv_J_per_kgK = {k['cv']:g}                    # gamma = 1 + r / cv
charge = "{k['charge']}"                      # "premixed" (fuel in the charge at IVC) or "air" (direct injection)

[boundary]                              # REQUIRED: defaults of a run (estimate --intake-pressure etc. override)
intake_pressure_bar = {k['p_in']:g}
intake_temperature_K = {k['t_in']:g}
exhaust_pressure_bar = {k['p_ex']:g}
exhaust_temperature_K = {k['t_ex']:g}

# [uncertainty]                         # one-sigma uncertainties of this description (defaults shown)
# compression_ratio = 0.3
# tdc_phase_deg = 0.3

# [indicating]                          # the pressure data: 'enclosed-mass tdc --out' writes tdc_offset_deg
# tdc_offset_deg = 0.0                  # the data's angle of the true firing TDC
# pegging = "fit"                       # "intake", "fit" or "none" (default: the method's own)
"""
    return text


def write_engine_template(path, kind: str = "si") -> Path:
    """Write :func:`engine_template` to ``path`` (refused when it exists: never overwrites a file).

    Raises
    ------
    ValueError
        Unknown kind, or ``path`` exists.
    """
    path = Path(path)
    if path.exists():
        raise ValueError(f"{path} exists; choose another --out (a template never overwrites a file)")
    text = engine_template(kind, name=path.stem or "my-engine")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "x", encoding="utf-8") as fh:
        fh.write(text)
    return path
