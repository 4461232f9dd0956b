"""The contract-breaking fixtures in models/contract: remade byte for byte by their generator,
and refused by this package's own contract check (the Rust side, gridinfer, is tested on the
same files in tests/infer.rs)."""

import pytest

from conftest import REPO
from semgrid_train.contract import ContractError, check_file
from semgrid_train.fixtures import fixtures

CONTRACT = REPO / "models" / "contract"


@pytest.mark.parametrize("name", sorted(fixtures()))
def test_fixture_is_committed_as_generated_and_refused(name, tmp_path):
    import onnx

    made = fixtures()[name]
    path = tmp_path / name
    onnx.save(made, path)
    assert path.read_bytes() == (CONTRACT / name).read_bytes(), f"models/contract/{name} differs from the generator's"
    with pytest.raises(ContractError):
        check_file(CONTRACT / name)


def test_every_committed_fixture_has_a_generator():
    assert sorted(p.name for p in CONTRACT.glob("*.onnx")) == sorted(fixtures())
