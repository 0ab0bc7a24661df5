"""``gridnav texture``: each generator version's maps against the authors' test sets.

For every size asked, draws ``maps`` maps of each generator version (seed
``seed``) and compares their texture (:mod:`gridnav_env.texture`) with the
authors' 1,000 test maps: the component-size histogram, the lone-cell shares,
the density, the expert's path length and the detour ratio, each with its
two-sample p-value. Seconds on two cores; no model is involved.
"""

from __future__ import annotations

from dataclasses import asdict

from gridnav_env.datasets import generate_maps, vin_author_test_set
from gridnav_env.storage import write_json_atomic
from gridnav_env.texture import COMPONENT_BINS, PER_MAP_VALUES, Texture, compare_textures, map_texture

from ..cli.settings import TextureSettings

#: The p-value under which :func:`texture_report` calls a test a rejection.
REJECT_BELOW = 0.01


def texture_study(settings: TextureSettings) -> dict:
    """Every statistic and p-value: ``{"settings", "sizes": {size: {"authors": ..., "v0": {..., "p": ...}}}}``."""
    out: dict = {"settings": asdict(settings), "reject_below": REJECT_BELOW, "sizes": {}}
    for size in settings.sizes:
        authors = map_texture(vin_author_test_set(size))
        row = {"authors": authors.summary()}
        for version in settings.versions:
            drawn = map_texture(generate_maps(settings.maps, size, settings.seed, version=version))
            row[f"v{version}"] = {**drawn.summary(), "p": compare_textures(drawn, authors),
                                  "max_bin_gap": _max_bin_gap(drawn, authors)}
        out["sizes"][str(size)] = row
    return out


def _max_bin_gap(a: Texture, b: Texture) -> float:
    return float(abs(a.component_shares - b.component_shares).max())


def texture_report(result: dict) -> str:
    """The study as markdown: per size, one row per map set, then its tests."""
    lines = []
    for size, row in result["sizes"].items():
        lines += [f"### {size}x{size}", "",
                  "| maps | n | " + " | ".join(f"size {b}" for b in COMPONENT_BINS)
                  + " | lone cells | maps with one | density | path length | detour ratio |",
                  "| --- | ---: | " + " | ".join("---:" for _ in COMPONENT_BINS) + " | ---: |" * 5]
        for name, s in row.items():
            cells = [f"{100 * s['components'][b]:.1f}%" for b in COMPONENT_BINS]
            cells += [f"{100 * s['lone_cell_share']:.2f}%", f"{100 * s['maps_with_lone_share']:.1f}%",
                      f"{100 * s['mean_density']:.1f}%", f"{s['mean_path_length']:.2f}",
                      f"{s['mean_detour_ratio']:.4f}"]
            lines.append(f"| {name} | {s['maps']} | " + " | ".join(cells) + " |")
        lines += ["", "| maps | largest bin gap | p components (chi2) | p maps with a lone cell (chi2) | "
                  + " | ".join(f"p {v} (KS)" for v in PER_MAP_VALUES) + " | rejects at p < 0.01 |",
                  "| --- | ---: | ---: | ---: | " + " | ".join("---:" for _ in PER_MAP_VALUES) + " | --- |"]
        for name, s in row.items():
            if name == "authors":
                continue
            p = s["p"]
            rejected = [k for k, v in p.items() if v < result["reject_below"]]
            lines.append(f"| {name} | {100 * s['max_bin_gap']:.1f} pt | {p['components']:.3g} | "
                         f"{p['maps_with_lone']:.3g} | "
                         + " | ".join(f"{p[v]:.3g}" for v in PER_MAP_VALUES) + f" | {', '.join(rejected) or 'none'} |")
        lines.append("")
    return "\n".join(lines)


def run_texture(settings: TextureSettings, out: str | None = None) -> dict:
    """Run the study, print its report, and write the numbers to ``out`` (JSON, atomically) if given."""
    result = texture_study(settings)
    print(texture_report(result))
    if out is not None:
        write_json_atomic(out, result)
    return result


__all__ = ["REJECT_BELOW", "TextureSettings", "run_texture", "texture_report", "texture_study"]
