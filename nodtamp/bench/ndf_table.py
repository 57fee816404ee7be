"""The text table of ``nodtamp bench ndf``'s figures (:func:`nodtamp.bench.ndf.run_ndf_benchmark`)."""

from __future__ import annotations

__all__ = ["format_table"]


def format_table(f: dict) -> str:
    lines = [
        f"occupancy IoU, held-out mugs: full {f['iou_full']:.3f}  partial {f['iou_partial']:.3f}",
        f"invariance error (max relative): {f['invariance_error']:.2e}",
        "transfer                 median mm  max mm  median deg  max deg",
    ]
    rows = list(f["transfer"].items()) + [(f"full-cloud {k}", v) for k, v in f.get("transfer_full", {}).items()]
    rows += [(f"ood {k}", v) for k, v in f.get("transfer_ood", {}).items()]
    for k, v in rows:
        if v is None:
            lines.append(f"  {k:<22} (no trained weights for this category)")
        else:
            tilt = (f"   (modulo the free axis; full angle median {v['median_full_deg']:.1f}, "
                    f"max {v['max_full_deg']:.1f} deg; across the axis median {v['median_radial_mm']:.1f}, "
                    f"max {v['max_radial_mm']:.1f} mm)" if "median_full_deg" in v else "")
            lines.append(f"  {k:<22} {v['median_mm']:9.1f} {v['max_mm']:7.1f} {v['median_deg']:11.1f} "
                         f"{v['max_deg']:8.1f}{tilt}")
    s = f["speed"]
    lines.append(f"20-pose trajectory: batched {s['batched_s']:.2f} s ({s['batched_err_mm']:.1f} mm), "
                 f"sequential {s['sequential_s']:.2f} s ({s['sequential_err_mm']:.1f} mm), "
                 f"ratio {s['ratio']:.1f}x (adaptation after localisation: {s['adapt_only_ratio']:.1f}x); "
                 f"sequential with Gauss-Newton {s['sequential_gn_s']:.2f} s ({s['sequential_gn_err_mm']:.1f} mm); "
                 f"batched with a Gauss-Newton localisation {s['batched_gn_localize_s']:.2f} s "
                 f"({s['batched_gn_localize_err_mm']:.1f} mm)")
    if s.get("at_solve_budget"):
        b = s["at_solve_budget"]
        lines.append(f"  at solve's budget ({b['n_starts']} starts, {b['iters']} iterations): "
                     f"batched {b['batched_s']:.2f} s ({b['batched_err_mm']:.1f} mm), "
                     f"sequential {b['sequential_s']:.2f} s ({b['sequential_err_mm']:.1f} mm), ratio {b['ratio']:.1f}x")
    if s.get("s_per_skill"):
        k = s["s_per_skill"]
        lines.append(f"seconds per skill (solve's budget): median {k['median']:.2f}, max {k['max']:.2f} "
                     f"(median CPU {k['median_cpu']:.2f}); " + ", ".join(
                         f"{name} {v['seconds']:.2f}" for name, v in k["per_skill"].items()))
    if f.get("diagnostics"):
        lines.append("latent spectrum (s1 s2 s3) and decoder-frame spread over resamples, median / max deg")
        for cat, d in f["diagnostics"].items():
            sp, fs = d["latent_spectrum"], d["frame_spread_deg"]
            full, part = fs["full"], fs["partial"]
            lines.append(f"  {cat:<8} {sp[0]:.2f} {sp[1]:.3f} {sp[2]:.3f}   full {full['median']:5.1f} / "
                         f"{full['max']:5.1f}   partial {part['median']:5.1f} / {part['max']:5.1f}")
    return "\n".join(lines)
