"""The docs tell the truth about the repository.

The site builds with ``mkdocs build --strict`` (broken links, missing pages, a name
without API docs fail it); every public name of ``jilc.__all__`` is on the API page and
documents its arguments; the README is a short front page whose links resolve; the
architecture page's tree is the package's tree; nothing points outside the repository;
every cited section of docs/model.md exists; the examples run as the pages say; and the
committed result files the pages render agree with the code where that is cheap.
"""

import dataclasses
import importlib.util
import inspect
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

import jilc

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = ROOT / "docs"
MODEL_DOC = DOCS / "model.md"
RESULTS = DOCS / "results"
SOURCE_SUFFIXES = (".py", ".yaml", ".md", ".ipynb", ".toml")
README_MAX_LINES = 200
QUICK_START = ("pip install -e . && python -m jilc", "pip install -e '.[test]' && pytest -n auto")
BUILD_SECONDS = 60  # the site builds (the notebook not executed: test_app.py executes it) within this


def _tracked_files() -> list:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True)
    return [ROOT / line for line in out.stdout.splitlines() if (ROOT / line).is_file()]


def _pages() -> list:
    """The markdown pages of the site (docs/, but not the hook)."""
    return sorted(DOCS.rglob("*.md"))


def _hooks():
    """docs/hooks.py, imported as mkdocs imports it (by its path)."""
    spec = importlib.util.spec_from_file_location("jilc_docs_hooks", DOCS / "hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _anchor(heading: str) -> str:
    """GitHub's (and mkdocs' toc) anchor of a markdown heading."""
    a = heading.strip().lower()
    a = re.sub(r"[^\w\- ]", "", a)
    return a.replace(" ", "-")


def _anchors(page: Path) -> set:
    """The anchors of a page: its headings', and the API page's ``::: name`` entries."""
    text = page.read_text()
    anchors = {_anchor(h) for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}
    return anchors | set(re.findall(r"^::: ([\w.]+)$", text, flags=re.M))


# --------------------------------------------------------------------------- README


def test_the_readme_is_a_short_front_page_whose_first_commands_are_the_quick_start():
    assert len(README.splitlines()) <= README_MAX_LINES
    first_block = README.split("```bash\n", 1)[1].split("```", 1)[0]
    commands = [line.split("#", 1)[0].strip() for line in first_block.splitlines()]
    assert tuple(commands) == QUICK_START
    ci = (ROOT / ".ci" / "run").read_text()
    assert QUICK_START[1] + " -q" in ci  # CI runs the README's test command


def test_every_relative_link_of_the_readme_resolves():
    links = re.findall(r"\]\(([^)\s]+)\)", README)
    relative = [link for link in links if not re.match(r"[a-z]+://", link)]
    assert relative, "the README links into nothing"
    for link in relative:
        path, _, anchor = link.partition("#")
        target = ROOT / path
        assert target.exists(), link
        if anchor:
            assert target.suffix == ".md" and anchor in _anchors(target), link


@pytest.mark.slow
def test_the_readme_and_getting_started_show_one_python_example_and_it_runs():
    def example(text: str) -> str:
        return text.split("```python\n", 1)[1].split("```", 1)[0]

    code = example(README)
    assert code == example((DOCS / "getting-started.md").read_text())
    assert len(code.splitlines()) <= 10
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "'algorithm': 'bea'" in proc.stdout and "'gain_set': 'set2'" in proc.stdout


# --------------------------------------------------------------------------- the site


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site, built as CI builds it: ``mkdocs build --strict``, offline (the notebook
    page rendered without running it; tests/test_app.py executes the notebook)."""
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JILC_DOCS_EXECUTE": "false", "NO_MKDOCS_2_WARNING": "1"}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    seconds = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-5000:]
    print(f"\nmkdocs build --strict: {seconds:.1f} s")
    return out, seconds


@pytest.mark.slow
def test_the_site_builds_strict_and_in_time(site):
    out, seconds = site
    assert seconds < BUILD_SECONDS
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in _pages():
        uri = page.relative_to(DOCS).as_posix()
        assert uri in nav, f"{uri} is not in mkdocs.yml's nav"
        built = out / ("" if uri == "index.md" else re.sub(r"(README|index)?\.md$", "", uri)) / "index.html"
        assert built.is_file(), uri
        html = built.read_text()
        assert not re.search(r"\{\{\s*[\w.]+", html), f"{uri}: a placeholder was not rendered"
    assert (out / "notebooks" / "explore" / "index.html").is_file()


def test_every_placeholder_of_the_pages_renders_from_its_file():
    hooks = _hooks()
    names = [name for page in _pages() for name in hooks.placeholders(page.read_text())]
    assert len(names) > 50
    for page in _pages():
        hooks.render(page.read_text())  # raises KeyError naming the first that does not resolve
    with pytest.raises(KeyError, match=r"bench\.roles\.nothing: bench\.roles\.nothing is not in its file"):
        hooks.render("{{ bench.roles.nothing }}")
    assert hooks.fmt(1.8e7, "e2") == "1.80e7" and hooks.fmt(1.284, "x2") == "1.28×" and hooks.fmt(2048, ",") == "2,048"


# --------------------------------------------------------------------------- the API


def _reexported(package: str = "jilc") -> set:
    """The names a package's __init__.py imports (``from .x import y as y``, ``from . import m as m``)."""
    names = set()
    for line in (ROOT.joinpath(*package.split(".")) / "__init__.py").read_text().splitlines():
        if line.startswith("from "):
            for part in line.split(" import ", 1)[1].split("#")[0].split(","):
                names.add(part.split(" as ")[-1].strip())
    return names


def _api_entries() -> list:
    return re.findall(r"^::: ([\w.]+)$", (DOCS / "api.md").read_text(), flags=re.M)


def _public(name: str):
    """The object a public name stands for (``jilc.identify``, a callable module: its function)."""
    obj = getattr(jilc, name)
    return getattr(obj, name) if inspect.ismodule(obj) else obj


# The packages whose __all__ the API page documents, each under its own entries
# (``::: jilc.stepwise.init``); jilc's own are the entries of no other package.
API_PACKAGES = ("jilc.stepwise",)


def test_all_is_what_jilc_reexports_and_each_name_is_on_the_api_page():
    assert set(jilc.__all__) == _reexported() and len(jilc.__all__) == len(set(jilc.__all__))
    entries = [e for e in _api_entries() if not e.startswith(tuple(f"{p}." for p in API_PACKAGES))]
    documented = {e.split(".")[1] for e in entries}
    assert documented == set(jilc.__all__)
    for entry in entries:  # each entry is a public name (or the function a callable module stands for)
        _, name, *rest = entry.split(".")
        assert rest in ([], [name]), entry


@pytest.mark.parametrize("package", API_PACKAGES)
def test_a_packages_all_is_what_it_reexports_and_each_name_is_on_the_api_page(package):
    module = importlib.import_module(package)
    names = module.__all__
    assert set(names) == _reexported(package) and len(names) == len(set(names))
    entries = [e for e in _api_entries() if e.startswith(f"{package}.")]
    assert sorted(e[len(package) + 1:] for e in entries) == sorted(names)  # each once, nothing deeper


SECTION = re.compile(r"^(Args|Attributes|Returns|Raises|Yields):\s*$")


def _sections(doc: str) -> dict:
    """Google-style sections of a docstring: name -> its indented lines."""
    out, name = {}, None
    for line in doc.splitlines():
        m = SECTION.match(line)
        if m:
            name = m.group(1)
            out[name] = []
        elif name and (line.startswith(" ") or not line):
            out[name].append(line)
        else:
            name = None
    return out


def _names(lines: list) -> list:
    """The names an Args/Attributes section documents: its least indented lines
    (``q, qd: ...`` documents two; deeper lines continue a description)."""
    indent = min((len(line) - len(line.lstrip()) for line in lines if line.strip()), default=0)
    names = []
    for line in lines:
        m = re.match(rf"^ {{{indent}}}([*\w][\w, *]*?)(?: \([^)]*\))?:(?:\s|$)", line)
        if m:
            names += [p.strip().lstrip("*") for p in m.group(1).split(",")]
    return names


def _fields(cls) -> list:
    if hasattr(cls, "_fields"):
        return list(cls._fields)
    return [f.name for f in dataclasses.fields(cls)]


def _documented_names() -> list:
    """jilc's public names and those of the API page's packages (``jilc.stepwise.init``)."""
    return sorted(jilc.__all__) + [f"{p}.{n}" for p in API_PACKAGES for n in importlib.import_module(p).__all__]


@pytest.mark.parametrize("name", _documented_names())
def test_every_public_function_and_class_documents_its_arguments(name):
    package, _, attr = name.rpartition(".")
    obj = getattr(importlib.import_module(package), attr) if package else _public(name)
    doc = inspect.getdoc(obj)
    assert doc and doc.splitlines()[0].strip(), f"{name}: no docstring"
    sections = _sections(doc)
    if inspect.isclass(obj):
        assert sorted(_names(sections.get("Attributes", []))) == sorted(_fields(obj)), name
        return
    params = [p for p in inspect.signature(obj).parameters if p != "self"]
    documented = _names(sections.get("Args", []))
    assert sorted(documented) == sorted(params), f"{name}: Args documents {documented}, the signature has {params}"
    returns_none = inspect.signature(obj).return_annotation in (None, "None")
    assert ("Raises" if returns_none else "Returns") in sections, f"{name}: no Returns section"


# --------------------------------------------------------------------------- the architecture page


def _tree() -> set:
    """The paths of the architecture page's tree: the fenced block under "## The tree",
    one entry per line, 2 spaces of indentation per level (deeper lines continue a
    description)."""
    section = (DOCS / "architecture.md").read_text().split("\n## The tree\n", 1)[1]
    block = section.split("```", 2)[1]
    paths, stack = set(), []
    for line in block.splitlines()[1:]:
        m = re.match(r"^( *)(\S+)", line)
        if not m or len(m.group(1)) > 8:  # continuation lines of a description
            continue
        depth, name = len(m.group(1)) // 2, m.group(2)
        if not (name.endswith("/") or "/" in name or re.search(r"\.\w+$", name)):
            continue
        stack = stack[:depth] + [name.rstrip("/")]
        paths.add("/".join(stack))
    return paths


@pytest.mark.parametrize("package", ["jilc", "hydra_plugins"])
def test_the_architecture_tree_lists_every_module_and_nothing_else(package):
    listed = _tree()
    # every module; a subpackage's __init__.py only re-exports, its folder's line stands for it
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / package).rglob("*.py")
               if "__pycache__" not in p.parts and not (p.name == "__init__.py" and p.parent != ROOT / package)}
    listed_modules = {p for p in listed if p.startswith(package + "/") and p.endswith(".py")}
    assert {p.rsplit("/", 1)[0] for p in modules} <= listed | {package}, "a subpackage's folder is not listed"
    assert modules - listed_modules == set(), "modules missing from docs/architecture.md"
    assert listed_modules - modules == set(), "docs/architecture.md lists modules that do not exist"


def test_every_other_path_of_the_architecture_tree_exists():
    listed = _tree()
    assert {"conf", "sweeps", "docs", "notebooks", "tests", "docs/model.md"} <= listed
    for p in listed:
        assert (ROOT / p).exists(), p


# --------------------------------------------------------------------------- links and citations


def test_nothing_in_the_repository_points_outside_it():
    outside = "../" + "shared"  # spelled apart so that this file does not match itself
    pattern = re.compile(re.escape(outside) + r"|\b" + "SP" + r"EC\b")
    offenders = []
    for path in _tracked_files():
        if path.suffix in SOURCE_SUFFIXES or path.name == "run":
            for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
                if pattern.search(line):
                    offenders.append(f"{path.relative_to(ROOT)}:{i}")
    assert offenders == []


def test_every_cited_section_of_the_model_doc_exists():
    anchors = _anchors(MODEL_DOC)
    cited = set()
    for path in _tracked_files():
        if path.suffix in SOURCE_SUFFIXES:
            cited |= set(re.findall(r"docs/model\.md#([\w\-]+)", path.read_text(errors="replace")))
    assert cited, "nothing cites docs/model.md"
    assert cited - anchors == set(), f"cited sections missing from docs/model.md; it has {sorted(anchors)}"


def test_no_page_claims_more_than_its_test_compares():
    """"bit for bit" and "byte for byte" only where a test compares for equality: the
    batching launcher's floats agree to rtol 1e-8, the sub-batches' to 1e-12."""
    for page in [ROOT / "README.md", *_pages()]:
        text = page.read_text()
        assert not re.search(r"bit for bit|bitwise|bit-for-bit", text), page
        for m in re.finditer(r"byte for byte", text):
            context = text[max(0, m.start() - 300): m.end() + 100]
            assert "the other files byte for byte" in context, (page, context)


# --------------------------------------------------------------------------- what the pages show runs


@pytest.mark.slow
def test_the_bad_value_example_is_what_the_cli_prints(tmp_path):
    page = (DOCS / "guide" / "configuration.md").read_text()
    block = page.split("$ python -m jilc ilc.eps=-1\n", 1)[1].split("```", 1)[0].strip()
    proc = subprocess.run([sys.executable, "-m", "jilc", "ilc.eps=-1", f"hydra.run.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == block


def _expand(key: str) -> list:
    """``a.{b,c}.d`` -> [a.b.d, a.c.d]; ``setN`` -> set1."""
    m = re.search(r"\{([^}]*)\}", key)
    if m:
        return [k for part in m.group(1).split(",") for k in _expand(key[:m.start()] + part + key[m.end():])]
    return [key.replace("setN", "set1")]


def test_every_key_of_the_configuration_table_is_a_key_of_the_config():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jilc.app import schema  # noqa: F401  (registers the structured config)

    page = (DOCS / "guide" / "configuration.md").read_text()
    table = page.split("\n## Keys\n", 1)[1].split("\n## ", 1)[0]
    keys = [k for line in table.splitlines() if line.startswith("| `")
            for k in re.findall(r"`([\w.{},]+)`", line.split("|")[1])]
    assert len(keys) > 30
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="config"), resolve=True)
    for key in keys:
        for k in _expand(key):
            node = cfg
            for part in k.split("."):
                assert isinstance(node, dict) and part in node, f"{key}: {k} is not a config key"
                node = node[part]


# --------------------------------------------------------------------------- the result files


def test_the_committed_bench_is_a_bench_run_and_renders():
    out = json.loads((RESULTS / "bench.json").read_text())
    meta = json.loads((RESULTS / "bench.meta.json").read_text())
    assert meta["command"].startswith("python -m jilc.bench ") and "--json" in meta["command"].split()
    assert {"command", "purpose", "commit", "machine", "wall_s", "date"} <= set(meta)
    assert {"results", "paper_table", "peers", "peak_rss_mb", "forward_dynamics_1024_s"} <= set(out)
    for r in out["results"]:
        assert {"impl", "batch", "dt", "dtype", "devices", "trial_steps_per_s", "s_per_iteration"} <= set(r), r
        assert r["impl"] in ("jax", "jax-variants", "jax-ur5", "numpy", "numba", "numpy-batch")
    hooks = _hooks()
    tables = hooks.bench_tables(out)
    jax_rows = [r for r in out["results"] if r["impl"].startswith("jax")]
    assert len(tables["jax"].splitlines()) == 2 + len(jax_rows)
    # the paper-table row is the first-guess model's, and says so
    assert all("first guess" in line for line in tables["paper"].splitlines()[2:])
    assert len(tables["paper"].splitlines()) == 2 + len(out["paper_table"])


def test_the_committed_calibration_is_the_calibrated_model():
    """docs/paper.md: the ladder's default (docs/results/calibration.json) is
    jilc/model/calibrated.py's model, and its recorded counts at dt = 1e-3 are those of
    the committed main job (the page's 1e-5 column is the record's own)."""
    from jilc.model.calibrated import CALIBRATED

    summary = json.loads((RESULTS / "calibration.json").read_text())
    best = next(f for f in summary["families"] if f["name"] == summary["default"]["family"])["best"]
    assert math.isclose(best["radius"], CALIBRATED["radius"], rel_tol=1e-5)
    assert math.isclose(best["co_margin"], CALIBRATED["co_margin"], rel_tol=1e-5)
    assert best["scale"] == CALIBRATED["disturbance_scale"] and best["placement"] == CALIBRATED["disturbance_placement"]
    for name in ("mass", "com", "inertia"):
        for j, want in enumerate(CALIBRATED[f"{name}_scale"]):
            assert math.isclose(best[f"{name}_{j + 1}"], want, rel_tol=1e-5), (name, j)
    for step, file in (("coarse", "calibrated_dt1e-3.json"),):
        runs = {(r["gain_set"], r["algorithm"]): r for r in json.loads((RESULTS / "paper" / file).read_text())["runs"]}
        got = [runs[(s, a)]["iterations"] for s in ("set1", "set2", "set3") for a in ("bea", "co")]
        assert got == best[step]["iterations"], step


def test_the_committed_identifications_are_what_the_page_says():
    runs = {k: json.loads((RESULTS / "identification" / f).read_text())
            for k, (f, _) in _hooks().IDENTIFICATION_FILES.items()}
    off, default, first = runs["disturbance_off"], runs["default"], runs["first_guess"]
    assert off["residual_rms"] < 1e-12 and off["rho_after"] < 1e-10  # exact without the disturbance
    assert first["rho_after"] < 1e-10  # a torque disturbance drops out (identify.repetitive)
    assert default["rho_after"] > 1 and default["residual_rms"] > 1e-4  # A(q) eta biases the fit
    assert all(r["converged_switched"] for r in default["runs"])  # ... and the runs still converge
    assert any(r["iterations_switched"] > r["iterations_without"] for r in first["runs"])  # costs trials
    for r in runs.values():
        assert r["trials"] == 2 and math.isclose(r["rho_before"], 0.9282, abs_tol=5e-4)


def test_plain_ilc_needs_no_more_iterations_than_the_constrained_algorithms():
    """docs/paper.md, "Safety beside speed"; and only a run's own constraint is left at its cut samples."""
    runs = json.loads((RESULTS / "paper" / "algorithm_all_dt1e-3.json").read_text())["runs"]
    by = {(r["gain_set"], r["algorithm"]): r for r in runs}
    dt = 2 * math.pi / round(2 * math.pi / 1e-3)
    for s in ("set1", "set2", "set3"):
        assert by[(s, "ilc")]["iterations"] <= min(by[(s, "co")]["iterations"], by[(s, "bea")]["iterations"])
        for algorithm, region in (("bea", "cylinder"), ("co", "box")):
            assert by[(s, algorithm)][f"{region}_excursion"]["time"] <= dt * 1.0001, (s, algorithm)


def test_every_committed_job_names_its_file():
    jobs = json.loads((RESULTS / "jobs.json").read_text())
    assert {"calibrated", "first_guess", "all_algorithms", "calibration"} <= set(jobs)
    for key, job in jobs.items():
        assert (RESULTS / job["file"]).is_file(), key
        assert job["command"].startswith("python -m jilc"), key
        assert {"wall_s", "max_rss_mb", "machine", "commit", "date"} <= set(job), key


def test_the_rendered_tuning_table_is_the_committed_verdict():
    hooks = _hooks()
    t = json.loads((DOCS / "tuning.json").read_text())
    rows = {}
    for line in hooks.tuning_source()["tables"]["verdict"].splitlines()[2:]:
        cells = [c.strip().strip("*") for c in line.strip().strip("|").split("|")]
        rows[(cells[0].lower(), cells[1])] = cells[2:]
    names = {"set 3": "set3", "best grid point": None, "tuned": "tuned"}
    verdict = {(r["algorithm"], r["set"]): r for r in t["verdict"]}
    assert len(rows) == 6
    for (algo, label), (nominal, robots, trials, cuts) in rows.items():
        name = names[label] or f"grid_{algo}"
        r = verdict[(algo, name)]
        assert int(nominal) == r["nominal"] and int(cuts) == r["nominal_cuts"], (algo, label)
        assert robots == f"{r['mean']:.2f} / {r['max']}", (algo, label)
        method = t["methods"]["grid" if name.startswith("grid") else name]
        assert trials.replace(",", "") == str(method["total_trials"]), (algo, label)
