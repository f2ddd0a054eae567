"""Every public name of rbx.identification is exercised by a test of this folder."""

import pathlib
import re

import rbx

HERE = pathlib.Path(__file__).parent


def test_every_public_name_is_tested():
    text = "\n".join(
        p.read_text() for p in HERE.glob("test_*.py") if p.name != pathlib.Path(__file__).name
    )
    names = [n for n in dir(rbx.identification) if not n.startswith("_")]
    untested = [n for n in names if not re.search(rf"(identification\.|import [\w, ]*){n}\b", text)]
    assert not untested, untested
