"""Reference pages generated from the code at build time (see conf.py)."""

from __future__ import annotations

import argparse
from pathlib import Path


def _cli_markdown() -> str:
    from enclosed_mass.cli import build_parser

    parser = build_parser()
    out = ["# Command-line reference", "",
           "Generated from the argparse parser of `enclosed-mass` (`enclosed_mass.cli.build_parser`); "
           "`enclosed-mass COMMAND --help` prints the same.", ""]
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    for name, p in sub.choices.items():
        out += [f"## `{name}`", "", helps.get(name, "") or "", "", "```text", p.format_usage().strip(), "```", "",
                "| option | help |", "|---|---|"]
        for act in p._actions:
            if isinstance(act, argparse._HelpAction):
                continue
            flags = ", ".join(f"`{s}`" for s in act.option_strings) or f"`{act.dest}`"
            text = (act.help or "").replace("%%", "%").replace("|", "\\|")
            if act.choices and not isinstance(act, argparse._SubParsersAction):
                text += " Choices: " + ", ".join(f"`{c}`" for c in act.choices) + "."
            out.append(f"| {flags} | {text} |")
        out.append("")
    return "\n".join(out)


def _engine_markdown() -> str:
    from enclosed_mass.models import description as ef

    out = ["# Engine-file reference", "",
           "Generated from the loader's schema (`enclosed_mass.models.description`). An engine file is TOML; "
           "it is validated on load: a missing required key, a value outside its range or an unknown key "
           "is an error naming the field, the value and the accepted range. Units are in the key names. "
           "Angles are in the file's `engine.angle_convention` (`tdc0`: firing TDC at 0 deg).", "",
           "## `[engine]`", "", "Keys: " + ", ".join(f"`{k}`" for k in ef._ENGINE_KEYS) + ".", "",
           "## `[gas]` words", "",
           f"`model` one of {', '.join(f'`{m}`' for m in ef._GAS_MODELS)}; `fuel` one of "
           f"{', '.join(f'`{m}`' for m in ef._FUELS)}; `charge` one of {', '.join(f'`{m}`' for m in ef._CHARGES)}.",
           ""]
    for table, fields in ef._SCHEMA.items():
        out += [f"## `[{table}]`", "", "| key | unit | accepted range | required | default |", "|---|---|---|---|---|"]
        for f in fields:
            rng = f"{f.low:g} .. {f.high:g}"
            default = "" if f.default is None else (f"{f.default / f.factor:g}" if isinstance(f.default, float)
                                                     and f.factor else f"{f.default}")
            out.append(f"| `{f.key}` | {f.unit} | {rng} | {'yes' if f.required else 'no'} | {default} |")
        out.append("")
    out += ["## Built-in engines", ""] + [f"- `{n}`" for n in ef.builtin_engines()] + [""]
    return "\n".join(out)


def _methods_markdown() -> str:
    import dataclasses

    from enclosed_mass.estimators import DEFAULT_METHOD
    from enclosed_mass.estimators.registry import METHOD_RECORDS

    def words(items):
        return ", ".join(f"`{x}`" for x in items) or "-"

    out = ["# Estimator methods", "",
           "Generated from the method registry (`enclosed_mass.estimators.registry.METHOD_RECORDS`), which the "
           "dispatcher `estimate()`, the options check and the command line's `--method` read. "
           f"The default is `{DEFAULT_METHOD}`. An option a method refuses raises (with the reason) instead of "
           "being ignored.", "",
           "| method | what it does | standard error covers | windows | own options | refuses |",
           "|---|---|---|---|---|---|"]
    for r in METHOD_RECORDS.values():
        windows = words(r.windows) + (", (start, end) [rad]" if r.custom_window else "")
        own = f"`{r.extra.__name__}`: " + words(f.name for f in dataclasses.fields(r.extra))
        refused = [f"`{k}` ({why})" for k, why in r.refuses.items()]
        refused += [] if r.variable_gas else ["`gas='variable'`"]
        refused += [f"`prior_temperature_std=None` ({r.needs_prior})"] if r.needs_prior else []
        out.append(f"| `{r.name}` | {r.description} | {r.standard_error or 'none'} | {windows} | {own} | "
                   f"{'; '.join(refused) or '-'} |")
    out += ["", "| method | pressure level | calibrated engine file | per-cycle prior | needs described |",
            "|---|---|---|---|---|"]
    for r in METHOD_RECORDS.values():
        out.append(f"| `{r.name}` | {'absolute' if r.absolute_level else 'fitted'} | "
                   f"{'its IVC-temperature prior' if r.calibrated else 'TDC phase and pegging only'} | "
                   f"{'yes' if r.per_cycle_prior else 'no'} | {words(r.described)} |")
    out.append("")
    return "\n".join(out)


def write_all(folder: Path) -> None:
    """Write the generated pages into ``folder`` (only when their text changed, so that
    Sphinx does not rebuild them needlessly)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in (("cli.md", _cli_markdown()), ("engine-file.md", _engine_markdown()),
                       ("methods.md", _methods_markdown())):
        path = folder / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
