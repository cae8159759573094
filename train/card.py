#!/usr/bin/env python3
"""Summaries for train/make-model.sh (standard library only).

    card.py loro FOLDS.tsv EPOCHS       leave-one-recording-out: pools the folds' test
                                        confusion matrices (every held-out window once) -> JSON
    card.py card MODEL_DIR NAME COMMAND the model card (Markdown) of a trained model, from its
                                        metrics.json, dataset-manifest.json, sidecar, loro.json
"""

from __future__ import annotations

import datetime
import json
import sys
from pathlib import Path


def recall(confusion):
    out = []
    for i, row in enumerate(confusion):
        n = sum(row)
        out.append(row[i] / n if n else None)
    return out


def loro(folds_tsv: str, epochs: str) -> dict:
    folds, pooled, classes = [], None, None
    for line in Path(folds_tsv).read_text().splitlines():
        path, cls, metrics_path = line.split("\t")
        m = json.loads(Path(metrics_path).read_text())
        classes = m["classes"]
        conf = m["test"]["confusion_matrix"]["matrix"]
        pooled = conf if pooled is None else [[a + b for a, b in zip(r, s)] for r, s in zip(pooled, conf)]
        windows = sum(map(sum, conf))
        folds.append({"held_out": path, "class": cls, "windows": windows,
                      "accuracy": m["test"]["accuracy"], "confusion": conf})
    total = sum(map(sum, pooled))
    correct = sum(pooled[i][i] for i in range(len(pooled)))
    accs = [f["accuracy"] for f in folds if f["accuracy"] is not None]
    return {"schema": "evgest-loro/1", "epochs_per_fold": int(epochs), "classes": classes,
            "folds": folds, "pooled_confusion": pooled, "windows": total,
            "accuracy": correct / total if total else None,
            "per_class_recall": dict(zip(classes, recall(pooled))),
            "mean_fold_accuracy": sum(accs) / len(accs) if accs else None}


def pct(x):
    return "-" if x is None else f"{100 * x:.1f} %"


def card(model_dir: str, name: str, command: str) -> str:
    d = Path(model_dir)
    m = json.loads((d / "metrics.json").read_text())
    manifest = json.loads((d / "dataset-manifest.json").read_text())
    sidecar = json.loads((d / f"{name}.json").read_text())
    classes = m["classes"]
    hp = m["hyperparameters"]
    sources = [s for s in manifest.get("sources", []) if s.get("augment") is None]
    lines = [f"# Model card: {name}", "",
             sidecar.get("description", ""), "",
             f"Made on {datetime.date.today().isoformat()} with:", "", "```sh", command, "```", "",
             "## Data", "",
             f"{len({s['source'] for s in sources})} recordings, classes {', '.join(classes)}; "
             f"split `{manifest.get('split')}`"
             + (f" (held out: {', '.join(manifest['hold_out'])})" if manifest.get("hold_out") else "")
             + f", test fraction {manifest.get('test_fraction')}; "
             f"{manifest.get('augment', {}).get('copies', 0)} augmented copies of each training part; "
             f"{manifest.get('transitions', 0)} transition windows.", "",
             "| class | train windows | test windows |", "|---|---:|---:|"]
    for c in classes:
        cnt = manifest.get("counts", {}).get(c, {})
        lines.append(f"| {c} | {cnt.get('train', 0)} | {cnt.get('test', 0)} |")
    init = hp.get("init_from")
    lines += ["", "## Training", "",
              f"C3D {'/'.join(map(str, hp['widths']))} + Dense {hp['dense']} ({hp['head']}), "
              f"{m['model']['macs_per_window'] / 1e6:.1f} M MACs and {m['model']['parameters']:,} "
              f"parameters; {m['epochs']} epochs, batch {hp['batch']}, Adam lr {hp['learning_rate']}, "
              f"dropout {hp['dropout']}, seed {hp['seed']}; "
              + (f"started from `{init['model']}` (fine-tuned)" if init else "from scratch")
              + f"; {m['training_seconds']:.0f} s on {m['environment']['device']}.", ""]
    t = m["test"]
    lines += ["## Results (measured)", ""]
    if t.get("accuracy") is not None:
        t["confusion"] = t["confusion_matrix"]["matrix"]
        lines += [f"Held-out test windows: accuracy **{pct(t['accuracy'])}** "
                  f"({sum(map(sum, t['confusion']))} windows).", "",
                  "| truth \\ predicted | " + " | ".join(classes) + " | recall |",
                  "|---|" + "---:|" * (len(classes) + 1)]
        for c, row, r in zip(classes, t["confusion"], recall(t["confusion"])):
            lines.append(f"| {c} | " + " | ".join(map(str, row)) + f" | {pct(r)} |")
    else:
        lines.append("No test split: this model has no held-out figure of its own.")
    lp = d / "loro.json"
    if lp.is_file():
        lo = json.loads(lp.read_text())
        lines += ["", f"**Leave-one-recording-out** ({len(lo['folds'])} folds, "
                      f"{lo['epochs_per_fold']} epochs each; every recording once held out, a model "
                      f"trained on the others): accuracy **{pct(lo['accuracy'])}** over "
                      f"{lo['windows']} held-out windows; recall "
                      + ", ".join(f"{c} {pct(r)}" for c, r in lo["per_class_recall"].items()) + ".", "",
                  "| held out | class | windows | accuracy |", "|---|---|---:|---:|"]
        for f in lo["folds"]:
            lines.append(f"| `{f['held_out']}` | {f['class']} | {f['windows']} | {pct(f['accuracy'])} |")
    op = d / "online.json"
    if op.is_file():
        on = json.loads(op.read_text())
        tg = on["targets"]
        lines += ["", "### Online: continuous held-out streams", "",
                  f"`evgest-classifier online` ({on['streams']} streams of {on['episodes']} "
                  f"actions from the held-out parts, in seeded orders with idle stretches, "
                  f"repeated and partial actions; stride {on['stride']}; the temperature fitted "
                  f"on the first {pct(on['calibration_share'])} of each held-out part, "
                  f"the figures measured on the rest). Targets: raw accuracy ≥ {pct(tg['raw_accuracy'])}, "
                  f"false triggers ≤ {tg['false_triggers_per_min']}/min, onset-to-decision p95 ≤ "
                  f"{tg['onset_p95_ms']:.0f} ms, ECE ≤ {tg['ece']}.", "",
                  "| temperature | raw accuracy | false triggers / min | onset p50 / p95 | ECE | missed | uncertain |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        ms = lambda v: "-" if v is None else f"{v:.0f} ms"
        for r in on["results"]:
            s = r["summary"]
            lines.append(f"| {r['temperature']:.2f} ({r['calibration']}) | {pct(s['raw_accuracy'])} | "
                         f"{s['false_triggers_per_min']:.1f} | {ms(s['onset_p50_ms'])} / {ms(s['onset_p95_ms'])} | "
                         f"{r['ece']:.3f} | {s['missed']} of {s['episodes']} | {pct(s['uncertain_share'])} |")
        cal = sidecar.get("calibration")
        if cal:
            lines += ["", f"The sidecar carries temperature {cal['temperature']:.2f}; the classifier "
                          "applies it before anything reads the probabilities."]
    stream = sidecar.get("stream")
    if stream:
        lines += ["", f"**Streaming parts** ({len(stream['levels'])} levels and a head, "
                      f"`{name}.stream-*.onnx`): the classifier reuses the previous windows' work "
                      f"with them; composed, they gave the Keras network's output within "
                      f"{stream.get('max_abs_diff_vs_keras', 0):.1e} on the parity windows."]
    lines += ["", "## Limits", "",
              "Measured only on the recordings above: a model knows the operators, camera "
              "placements and sensor it was trained on. Check it with "
              "`evgest-classifier robustness` and `evgest-classifier offline` before a robot acts on it.", ""]
    return "\n".join(lines)


def main(argv):
    if len(argv) == 4 and argv[1] == "loro":
        print(json.dumps(loro(argv[2], argv[3]), indent=2))
    elif len(argv) == 5 and argv[1] == "card":
        print(card(argv[2], argv[3], argv[4]))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv)
