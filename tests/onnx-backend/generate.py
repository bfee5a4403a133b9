#!/usr/bin/env python3
"""Writes ONNX's own backend test cases out for the exact engine's conformance run.

    generate.py OUT_DIR

The pinned `onnx` wheel (tests/interop/requirements.txt) ships the generators of its node tests
(`onnx.backend.test.case.node.collect_testcases()`) and the "light" model-zoo networks under
`onnx/backend/test/data/light/`. Its own `cmd_tools generate-data` writes only the model tests,
so the node cases are written here the way it writes those:

    OUT_DIR/node/<case>/model.onnx
    OUT_DIR/node/<case>/test_data_set_N/input_K.pb, output_K.pb   (TensorProto)
    OUT_DIR/node/<case>/case.json                                  {"rtol", "atol", "kind"}
    OUT_DIR/light/<case>/...                                       the same layout

and the light models' inputs are made as ONNX's runner makes them (`generate_dummy_data(…,
seed=0, random=False)`), their reference outputs the `*_output_0.pb` the wheel carries.
Cases whose inputs are not tensors (sequences, maps, optionals) are written without data sets
and a `case.json` that says why; the runner reports them as not run.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, numpy_helper


def tensor_of(value, name: str) -> TensorProto | None:
    if isinstance(value, TensorProto):
        return value
    if isinstance(value, np.ndarray) or np.isscalar(value):
        return numpy_helper.from_array(np.asarray(value), name)
    return None


def write_case(directory: Path, model: onnx.ModelProto, data_sets, rtol, atol, kind) -> None:
    if directory.exists():
        shutil.rmtree(directory)
    directory.mkdir(parents=True)
    (directory / "model.onnx").write_bytes(model.SerializeToString())
    note = None
    for i, (inputs, outputs) in enumerate(data_sets):
        files = []
        for j, value in enumerate(inputs):
            name = model.graph.input[j].name if j < len(model.graph.input) else f"input_{j}"
            t = tensor_of(value, name)
            if t is None or not model.graph.input[j].type.HasField("tensor_type"):
                note = "an input that is not a tensor (sequence, map or optional)"
                break
            files.append((f"input_{j}.pb", t))
        for j, value in enumerate(outputs):
            name = model.graph.output[j].name if j < len(model.graph.output) else f"output_{j}"
            t = tensor_of(value, name)
            if t is None or not model.graph.output[j].type.HasField("tensor_type"):
                note = "an output that is not a tensor (sequence, map or optional)"
                break
            files.append((f"output_{j}.pb", t))
        if note:
            break
        data_set = directory / f"test_data_set_{i}"
        data_set.mkdir()
        for file_name, t in files:
            (data_set / file_name).write_bytes(t.SerializeToString())
    meta = {"rtol": float(rtol), "atol": float(atol), "kind": kind}
    if note:
        for d in directory.glob("test_data_set_*"):
            shutil.rmtree(d)
        meta["not_run"] = note
    (directory / "case.json").write_text(json.dumps(meta, sort_keys=True) + "\n")


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    out = Path(sys.argv[1])
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    import onnx.backend.test.case.model as model_cases
    from onnx.backend.test.case.node import collect_testcases
    from onnx.backend.test.runner import Runner

    node_cases = collect_testcases()
    for case in node_cases:
        write_case(out / "node" / case.name, case.model, case.data_sets or [], case.rtol,
                   case.atol, "node")
    light_dir = Path(onnx.__file__).parent / "backend" / "test" / "data" / "light"
    light = 0
    for case in model_cases.collect_testcases():
        if case.kind == "real":
            path = light_dir / f"light_{case.model_name}.onnx"
            model = onnx.load(str(path))
            inits = {i.name for i in model.graph.initializer}
            inputs = [
                Runner.generate_dummy_data(x, seed=0, name=case.model_name, random=False)
                for x in model.graph.input
                if x.name not in inits
            ]
            outputs = []
            for i in range(len(model.graph.output)):
                t = TensorProto()
                t.ParseFromString((light_dir / f"light_{case.model_name}_output_{i}.pb").read_bytes())
                outputs.append(t)
            write_case(out / "light" / case.name, model, [(inputs, outputs)], case.rtol,
                       case.atol, "light")
            light += 1
        elif case.model is not None and case.data_sets:
            write_case(out / "node" / case.name, case.model, case.data_sets, case.rtol,
                       case.atol, "simple")
    (out / "onnx-version").write_text(onnx.__version__ + "\n")
    print(f"generate: onnx {onnx.__version__}: {len(node_cases)} node cases and {light} light "
          f"models in {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
