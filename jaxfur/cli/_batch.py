"""``jaxfur fit-batch``: the fits of a TOML manifest as one batched solve.

    [[fit]]
    name = "tiger"                       # the fit's folder under --out
    scene = "tiger.toml"                 # default: the built-in dog
    targets = ["t0.png:fu=0", "t1.png:fu=1"]
    truth = "tiger_truth.json"           # optional: the parameter error in the report

Everything is read and checked before solving (manifest, scenes, targets, truth files,
output folders against inputs, memory); nothing is written until the solve is done.

Across processes or hosts (``--distributed`` in a cluster's environment, or
``--coordinator HOST:PORT --num-processes N --process-id I``): JAX's multi-process runtime
connects them, each process fits every N-th entry of the manifest on its own devices and
writes those fits' folders, and process 0 writes the one ``batch.json`` of all of them
(``--out`` on a filesystem every host sees).
"""

from __future__ import annotations

import os
import re
import sys
import time

from ..io._keys import Path, Str, check_table, show
from ._fit import fit_factors, params_error, parse_target, progress_bar_of, settings, write_fit
from ._interrupt import writing_outputs
from ._util import UsageError

MANIFEST_KEYS = {
    "name": Str(),
    "scene": Path("a scene file name"),
    "targets": None,  # checked on its own: a list of 'IMAGE:fu=F' strings
    "truth": Path("a parameter JSON file name"),
}
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


def read_manifest(path):
    """The manifest's fits as ``(name, scene, targets, truth)``, paths resolved against
    its folder; every message names the manifest and the entry."""
    from ..io._input import read_toml

    d = read_toml(path, "manifest")
    allowed = ", ".join(sorted(MANIFEST_KEYS))
    if set(d) - {"fit"} or not isinstance(d.get("fit"), list) or not d["fit"]:
        got = ", ".join(sorted(d)) or "nothing"
        raise UsageError(
            f"manifest {path}: expected [[fit]] tables only (keys {allowed}), got {got}"
        )
    base = os.path.dirname(os.path.abspath(path))
    resolve = lambda p: None if p is None else (p if os.path.isabs(p) else os.path.join(base, p))  # noqa: E731
    fits, names = [], set()
    for i, e in enumerate(d["fit"]):
        where = f"manifest {path}: fit[{i}]"
        if not isinstance(e, dict):
            raise UsageError(f"{where} = {show(e)}: expected a [[fit]] table")
        specs = e.get("targets")
        v = check_table({k: x for k, x in e.items() if k != "targets"}, MANIFEST_KEYS, where, ".")
        name = v.get("name")
        if name is None or not _NAME.fullmatch(name) or name in names or name in (".", ".."):
            raise UsageError(
                f"{where}.name = {show(name)}: must be a unique folder name "
                "(letters, digits, _ . -)"
            )
        names.add(name)
        if not isinstance(specs, list) or not specs or not all(isinstance(s, str) for s in specs):
            raise UsageError(
                f"{where} ({name}): targets = {show(specs)}: must be a list of 'IMAGE:fu=F' strings"
            )
        targets = [parse_target(s, base) for s in specs]
        if any(t.fit_fu or t.scene or t.mask for t in targets):
            raise UsageError(
                f"{where} ({name}): a batch fit needs every fu given and one scene per fit (no "
                "fu=?, :scene= or :mask=)"
            )
        fits.append((name, resolve(v.get("scene")), targets, resolve(v.get("truth"))))
    if len({len(f[2]) for f in fits}) > 1:
        raise UsageError(
            f"manifest {path}: every fit needs the same number of targets, got "
            f"{[len(f[2]) for f in fits]}"
        )
    return fits


def _same_lights(a, b) -> bool:
    import numpy as np

    return len(a) == len(b) and all(
        np.allclose(x.direction, y.direction) and np.allclose(x.color, y.color)
        for x, y in zip(a, b)
    )


def fit_batch_command(args) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ..fitting._batch import fit_batch
    from ..fitting._distributed import gather, initialize, share
    from ..fitting._unknowns import FreeSetError
    from ..io._budget import check_memory, fit_bytes, max_pixels_override
    from ..io._errors import InputError
    from ..io._input import current_inputs
    from ..io._output import check_outputs, output_folder, write_json
    from ..render._render import scene_gbuffer
    from ..scene._file import load_scene
    from ..scene._params_file import load_params
    from ._fit import command_line, compile_cache, load_target
    from ._util import gl_max_texture

    pid, n_proc = _processes(args, initialize)
    compile_cache(args)
    output_folder(args.out, "--out")  # the folder itself, before anything is read
    free, n_free, start, truth_all, start_factors = settings(args)
    all_entries = read_manifest(args.manifest)
    entries = [all_entries[i] for i in share(len(all_entries), pid, n_proc)]
    if not entries:
        raise UsageError(
            f"manifest {args.manifest}: {len(all_entries)} fit(s) for {n_proc} processes; "
            "every process needs one at least"
        )
    names = [name for name, *_ in entries]
    files = ["batch.json"] + [f"{n}/{f}" for n in names for f in ("params.json", "report.json")]
    folder = output_folder(args.out, "--out", files)
    for n in names:
        sub = os.path.join(args.out, n)
        if os.path.lexists(sub) and not os.path.isdir(sub):
            raise UsageError(f"--out {args.out}: {sub} (fit {n}) exists and is not a folder")
    mp, max_texture = max_pixels_override(args.max_pixels), gl_max_texture()
    fur = (start, start_factors)  # the fits' fur; the scenes wear the start's factors
    scenes = [
        load_scene(scene, max_pixels=mp, max_side=max_texture, fur=fur)
        for _, scene, _, _ in entries
    ]
    h, w = scenes[0].camera.height, scenes[0].camera.width
    for name, s in zip(names, scenes):
        if (s.camera.height, s.camera.width) != (h, w):
            raise UsageError(
                f"fit {name}: its scene renders {s.camera.width}x{s.camera.height}, the first "
                f"{w}x{h}: one size per batch"
            )
        if not _same_lights(s.lights, scenes[0].lights):
            raise UsageError(
                f"fit {name}: its scene's lights differ from the first fit's; a batch shares one "
                "lighting"
            )
    truths = [
        load_params(t, f"fit {name}: truth") if t is not None else truth_all
        for name, _, _, t in entries
    ]
    images = np.stack(
        [
            np.stack([load_target(t.image, (h, w), f"fit {name}: target") for t in targets])
            for name, _, targets, _ in entries
        ]
    )
    fus = np.array([[t.fu for t in targets] for _, _, targets, _ in entries], np.float32)
    check_outputs([folder], current_inputs())
    n_dev = jax.local_device_count()  # this process's devices
    if len(entries) % n_dev:
        raise UsageError(f"{len(entries)} fits do not split over {n_dev} JAX devices evenly")
    check_memory(
        fit_bytes(h * w, fus.shape[1], n_free, fits=len(entries)),
        f"fit-batch of {len(entries)} fits x {fus.shape[1]} target(s) {w}x{h}",
        "the number of fits, the scenes' camera size or the --params fields",
    )
    gbs = [scene_gbuffer(s) for s in scenes]
    for name, g in zip(names, gbs):
        if not np.asarray(g.mask).any():
            raise InputError(f"fit {name}: the camera sees no part of the mesh; no pixel to fit")
    try:
        gb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *gbs)
    except ValueError as e:
        raise UsageError(
            f"the fits' scenes use different maps (wetness, tangent, drying): {e}"
        ) from None
    print(
        f"fit-batch: {len(entries)} fits x {fus.shape[1]} targets, {w}x{h}, {n_dev} device(s)",
        file=sys.stderr,
    )
    progress = progress_bar_of(f"fit-batch [{args.solver}]", time.perf_counter(), batch=True)
    try:
        res = fit_batch(
            gb,
            scenes[0].lights,
            images,
            fus,
            start,
            free,
            solver=args.solver,
            max_steps=args.max_steps,
            space=args.space or "linear",
            progress=progress,
        )
    except FreeSetError as e:
        raise params_error(e) from None
    except ValueError as e:  # fit_batch's own checks of its inputs, made before it solves
        raise InputError(str(e)) from None
    if int(res.steps.max()) < args.max_steps:
        print(file=sys.stderr)
    summary = {
        "solver": args.solver,
        "space": args.space or "linear",
        "compile_seconds": res.compile_s,
        "run_seconds": res.run_s,
        "devices": n_dev,
        "processes": n_proc,
        "command": command_line(),
        "fits": {},
    }
    with writing_outputs():  # every fit's files and batch.json, or none
        folder.create()
        for (name, scene, targets, _), truth, r in zip(entries, truths, res.fits):
            report = r.report(truth)
            report["targets"] = [{"image": t.image, "fu": t.fu, "scene": scene} for t in targets]
            factors = fit_factors(r, report, start_factors, len(scenes[0].lights))
            write_fit(folder, name, r, report, factors)
            summary["fits"][name] = {
                "converged": r.converged,
                "message": r.message,
                "loss": r.loss,
                "steps": r.steps,
            }
            print(f"  {name}: {r.message}, loss {r.loss:.3e} after {r.steps} steps")
        every = gather(summary)  # each process's fits, on every process
        if pid == 0:
            if n_proc > 1:
                summary["fits"] = {k: v for part in every for k, v in part["fits"].items()}
                summary["fits"] = {n: summary["fits"][n] for n, *_ in all_entries}
                summary["compile_seconds"] = [p["compile_seconds"] for p in every]
                summary["run_seconds"] = [p["run_seconds"] for p in every]
                summary["devices"] = [p["devices"] for p in every]
            write_json(folder.file("batch.json"), summary)
    n_ok = sum(int(v["converged"]) for part in every for v in part["fits"].values())
    print(
        f"{n_ok}/{len(all_entries)} fits converged "
        f"(compile {res.compile_s:.2f} s, run {res.run_s:.2f} s); wrote {args.out}"
    )
    return 0 if n_ok == len(all_entries) else 1


def _processes(args, initialize):
    """``(process id, process count)``: 1 process unless asked to join JAX's runtime."""
    explicit = [args.coordinator, args.num_processes, args.process_id]
    if not args.distributed and all(v is None for v in explicit):
        return 0, 1
    if not args.distributed and any(v is None for v in explicit):
        raise UsageError("--coordinator, --num-processes and --process-id go together")
    if args.num_processes is not None and not (
        args.num_processes >= 1 and 0 <= args.process_id < args.num_processes
    ):
        raise UsageError(
            f"--process-id {args.process_id} --num-processes {args.num_processes}: expected "
            "0 <= id < N"
        )
    return initialize(args.coordinator, args.num_processes, args.process_id)
