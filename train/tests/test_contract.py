"""Export writes contract-v1 files for every backbone and input set; the checker refuses files
that break the contract, naming what is wrong."""

import json

import numpy as np
import onnx
import pytest

from semgrid_train.contract import (CLASS_NAMES, INPUT_SETS, KEYS, ContractError, check, check_file,
                                    metadata)
from semgrid_train.export import write_onnx
from semgrid_train.model import build_model

SMALL = {"m3l": dict(width=0.25, aspp_channels=16), "x41": dict(aspp_channels=16), "x65": dict(aspp_channels=16)}


def spec(n):
    return [{"transform": "identity", "mean": 0.0, "std": 1.0}] * n


@pytest.mark.parametrize("inputs", ["i", "id", "ido"])
@pytest.mark.parametrize("backbone", ["m3l", "x41", "x65"])
def test_export_follows_contract_v1(tmp_path, backbone, inputs):
    names = INPUT_SETS[inputs]
    model = build_model(backbone, len(names), **SMALL[backbone]).eval()
    path = tmp_path / "m.onnx"
    meta = metadata(backbone, names, spec(len(names)), {"iterations": 0, "seed": 0})
    write_onnx(model, len(names), path, meta, opset=18)
    c = check_file(path)
    assert c.backbone == backbone and c.inputs == names
    m = onnx.load(str(path))
    props = {p.key: p.value for p in m.metadata_props}
    assert set(props) == set(KEYS)
    assert props["semgrid.contract"] == "1"
    assert props["semgrid.inputs"] == ",".join(names)
    assert props["semgrid.classes"].split(",") == list(CLASS_NAMES)
    assert len(json.loads(props["semgrid.normalisation"])) == len(names)
    assert max(o.version for o in m.opset_import if o.domain in ("", "ai.onnx")) >= 17
    shape = lambda v: [d.dim_value or d.dim_param for d in v.type.tensor_type.shape.dim]
    assert [i.name for i in m.graph.input] == ["grid"]
    assert shape(m.graph.input[0]) == ["N", len(names), 501, 1001]
    assert [o.name for o in m.graph.output] == ["logits"]
    assert shape(m.graph.output[0]) == ["N", 12, 501, 1001]
    if backbone == "m3l":
        import onnxruntime as ort

        s = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        out = s.run(None, {"grid": np.zeros((2, len(names), 501, 1001), np.float32)})[0]
        assert out.shape == (2, 12, 501, 1001)


def good():
    names = INPUT_SETS["id"]
    meta = metadata("m3l", names, spec(3), {"seed": 1})
    ins = [("grid", ["N", 3, 501, 1001])]
    outs = [("logits", ["N", 12, 501, 1001])]
    return meta, ins, outs


def test_a_good_description_passes():
    c = check(*good(), opset=17)
    assert c.layer_indices == [0, 1, 2] and c.channels == 3


@pytest.mark.parametrize("change,message", [
    (lambda m, i, o: m.pop("semgrid.training"), "semgrid.training is missing"),
    (lambda m, i, o: m.update({"semgrid.contract": "3"}), "this reader takes '1' or '2'"),
    (lambda m, i, o: m.update({"semgrid.contract": "2"}), "expected exactly one named 'layers'"),
    (lambda m, i, o: m.update({"semgrid.inputs": "intensity,height,observability"}), "'height' is not a layer"),
    (lambda m, i, o: m.update({"semgrid.normalisation": "[{"}), "semgrid.normalisation is not JSON"),
    (lambda m, i, o: m.update({"semgrid.normalisation": json.dumps(spec(2))}), "list of 3 objects"),
    (lambda m, i, o: m.update({"semgrid.normalisation": json.dumps([{"transform": "sqrt", "mean": 0, "std": 1}] * 3)}),
     "transform 'sqrt'"),
    (lambda m, i, o: m.update({"semgrid.normalisation": json.dumps([{"transform": "identity", "mean": 0, "std": 0}] * 3)}),
     "std must be positive"),
    (lambda m, i, o: m.update({"semgrid.classes": "car,road"}), "semgrid.classes"),
    (lambda m, i, o: m.update({"semgrid.training": "[1]"}), "must be a JSON object"),
    (lambda m, i, o: i.__setitem__(0, ("input", ["N", 3, 501, 1001])), "exactly one named 'grid'"),
    (lambda m, i, o: i.__setitem__(0, ("grid", ["N", 5, 501, 1001])), "expected [N, 3, 501, 1001]"),
    (lambda m, i, o: o.__setitem__(0, ("logits", ["N", 12, 512, 1024])), "expected [N, 12, 501, 1001]"),
    (lambda m, i, o: o.append(("aux", ["N", 12, 501, 1001])), "exactly one named 'logits'"),
])
def test_each_break_is_refused_with_its_own_message(change, message):
    meta, ins, outs = good()
    change(meta, ins, outs)
    with pytest.raises(ContractError, match=None) as e:
        check(meta, ins, outs)
    assert message in str(e.value)


def good_v2():
    meta, _, _ = good()
    meta["semgrid.contract"] = "2"
    ins = [("layers", ["N", 5, 501, 1001], "float32")]
    outs = [("classes", ["N", 501, 1001], "uint8"), ("logits", ["N", 12, 501, 1001], "float32")]
    return meta, ins, outs


def test_a_good_v2_description_passes():
    c = check(*good_v2(), opset=17)
    assert c.version == "2" and c.layer_indices == [0, 1, 2]


@pytest.mark.parametrize("change,message", [
    (lambda m, i, o: i.__setitem__(0, ("grid", ["N", 5, 501, 1001], "float32")), "exactly one named 'layers'"),
    (lambda m, i, o: i.__setitem__(0, ("layers", ["N", 3, 501, 1001], "float32")), "all five layers"),
    (lambda m, i, o: i.__setitem__(0, ("layers", ["N", 5, 501, 1001], "float16")), "expected float32"),
    (lambda m, i, o: o.pop(0), "expected 'classes' and 'logits'"),
    (lambda m, i, o: o.__setitem__(0, ("classes", ["N", 501, 1001], "float32")), "'classes' is float32, expected uint8"),
    (lambda m, i, o: o.__setitem__(0, ("classes", ["N", 12, 501, 1001], "uint8")), "expected [N, 501, 1001]"),
    (lambda m, i, o: o.__setitem__(1, ("logits", ["N", 12, 501, 1001], "float16")), "'logits' is float16"),
])
def test_each_v2_break_is_refused_with_its_own_message(change, message):
    meta, ins, outs = good_v2()
    change(meta, ins, outs)
    with pytest.raises(ContractError) as e:
        check(meta, ins, outs)
    assert message in str(e.value)


def test_upgrade_keeps_the_logits_and_adds_the_argmax(tmp_path):
    """A v1 export wrapped as v2: the same logits on raw layers as the v1 file on normalised
    ones, and classes equal to their argmax in every cell."""
    import onnxruntime as ort

    from semgrid_train.normalise import normalise
    from semgrid_train.upgrade import random_layers, upgrade_model

    names = INPUT_SETS["ido"]
    model = build_model("m3l", len(names), **SMALL["m3l"]).eval()
    norm = [{"transform": "log1p" if n == "observability" else "identity", "mean": 0.3, "std": 1.7} for n in names]
    v1 = tmp_path / "v1.onnx"
    write_onnx(model, len(names), v1, metadata("m3l", names, norm, {"seed": 0}), opset=18)
    v2 = tmp_path / "v2.onnx"
    onnx.save(upgrade_model(onnx.load(str(v1))), str(v2))
    assert check_file(v2).version == "2"
    layers = random_layers(5, 1)
    s1 = ort.InferenceSession(str(v1), providers=["CPUExecutionProvider"])
    s2 = ort.InferenceSession(str(v2), providers=["CPUExecutionProvider"])
    want = s1.run(["logits"], {"grid": normalise(layers, norm)})[0]
    classes, got = s2.run(["classes", "logits"], {"layers": layers})
    assert classes.dtype == np.uint8 and classes.shape == (1, 501, 1001)
    assert np.abs(got - want).max() <= 1e-5
    assert (classes == want.argmax(axis=1)).all()
    with pytest.raises(ContractError, match="only a version 1 file"):
        upgrade_model(onnx.load(str(v2)))


def test_old_opset_is_refused():
    with pytest.raises(ContractError, match="opset 16"):
        check(*good(), opset=16)
