"""RunOptions (jilc.engine.options): every run_ilc option once, with its default and a
doc line; run_ilc's signature, help and docstring are the fields; an unknown keyword
is refused by name; prepare takes the batch's options with the same defaults."""

from __future__ import annotations

import dataclasses
import inspect
import pydoc
import re

import pytest

import jilc
from jilc.engine.batch import prepare
from jilc.engine.options import RunOptions

FIELDS = dataclasses.fields(RunOptions)


def test_every_option_has_a_default_and_a_one_line_doc():
    assert len(FIELDS) == 51  # 27, the trial-level laws' 6 (docs/laws.md), the real arm's 17 (docs/robust.md), plant
    for f in FIELDS:
        assert f.default is not dataclasses.MISSING, f.name
        doc = f.metadata["doc"]
        assert doc and "\n" not in doc and len(doc) < 100, f.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        RunOptions().dt = 1.0


def test_run_ilc_signature_is_the_fields():
    params = list(inspect.signature(jilc.run_ilc).parameters.values())
    assert [p.name for p in params[:4]] == ["robot", "estimate", "gains", "algorithm"]
    options = params[4:]
    assert [p.name for p in options] == [f.name for f in FIELDS]
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in options)
    assert [p.default for p in options] == [f.default for f in FIELDS]
    text = pydoc.render_doc(jilc.run_ilc)  # help(jilc.run_ilc)
    assert "max_iterations: 'int' = 100" in text and "schedule: 'str | None' = None" in text


def test_run_ilc_docstring_describes_every_option():
    args = jilc.run_ilc.__doc__.split("Args:", 1)[1].split("Returns:", 1)[0]
    described = set(re.findall(r"^      (\w+(?:, \w+)*):", args, flags=re.M))
    names = {n for entry in described for n in entry.split(", ")}
    assert names >= {f.name for f in FIELDS}


def test_an_unknown_keyword_is_refused_naming_it():
    with pytest.raises(TypeError, match=r"^run_ilc\(\) got an unexpected keyword argument 'max_iteration'$"):
        jilc.run_ilc(jilc.paper_robot(), jilc.paper_estimate(), jilc.paper_gains("set1"), "bea", max_iteration=3)
    with pytest.raises(TypeError, match="'max_iteration'"):
        RunOptions.of("f", dict(max_iteration=3))
    assert RunOptions.of("f", dict(max_iterations=3)) == RunOptions(max_iterations=3)


def test_prepare_takes_the_batch_options_with_their_defaults():
    """prepare keeps its own keyword defaults: they are the options' (run_ilc passes
    every batch option to it, so they can only differ for prepare's other callers)."""
    keywords = {name: p.default for name, p in inspect.signature(prepare).parameters.items()
                if p.kind is inspect.Parameter.KEYWORD_ONLY}
    batch = {f.name: f.default for f in FIELDS if f.metadata["batch"]}
    assert keywords == batch
    assert RunOptions(dt=0.5).batch_args() == {**batch, "dt": 0.5}
    assert RunOptions(save_trajectories=5.0).traj_every == 5
