"""The suite's own rule for tools (tests/conftest.py): a test marked needs(...) runs
where its tools are on PATH; where one is missing it is skipped with the Debian
package named, and under CI=true it fails."""

import pytest

from tests import conftest


class _Item:
    """What the hook reads of a pytest item: its needs marks."""

    def __init__(self, *tools):
        self.marks = [pytest.mark.needs(*tools).mark]

    def iter_markers(self, name):
        return [m for m in self.marks if m.name == name]


@pytest.fixture
def without_llvm_mca(monkeypatch):
    """PATH without llvm-mca, with every other tool."""
    monkeypatch.setattr(conftest.shutil, "which", lambda tool: None if tool == "llvm-mca" else f"/usr/bin/{tool}")


def test_a_test_whose_tools_are_there_runs(without_llvm_mca, monkeypatch):
    monkeypatch.setenv("CI", "true")
    assert conftest.pytest_runtest_setup(_Item("objdump", "as")) is None


@pytest.mark.parametrize("ci", [None, "false", ""])
def test_a_missing_tool_skips_naming_its_debian_package(without_llvm_mca, monkeypatch, ci):
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.skip.Exception, match=r"^needs llvm-mca \(Debian: apt-get install llvm\)$"):
        conftest.pytest_runtest_setup(_Item("objdump", "llvm-mca"))


@pytest.mark.parametrize("ci", ["true", "True", "1"])
def test_a_missing_tool_fails_in_ci(without_llvm_mca, monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.fail.Exception, match=r"^needs llvm-mca \(Debian: apt-get install llvm\): "
                                                    r"missing with CI=true$"):
        conftest.pytest_runtest_setup(_Item("objdump", "llvm-mca"))


def test_the_tools_marks_name_the_tools_of_the_machine_code_tests():
    """The codegen and kernel-profile tests carry the mark (the hook acts on marks only)."""
    from tests import test_codegen, test_kernel_profile

    def tools(obj):
        return {t for m in getattr(obj, "pytestmark", []) if m.name == "needs" for t in m.args}

    codegen, profile = test_codegen, test_kernel_profile
    assert tools(codegen) == {"objdump"}
    mca = codegen.test_llvm_mca_puts_the_stage_kernels_near_130_cycles_an_iteration_bound_by_the_fma_pipes
    assert tools(mca) == {"llvm-mca"}
    assert tools(profile.test_llvm_mca_cycles_of_loops_whose_bound_is_known) == {"llvm-mca"}
    assert tools(profile.test_a_profile_of_a_small_batch) == {"objdump"}
    assert tools(profile.test_loops_of_an_assembled_object_file) == {"as", "objdump"}
    assert set(conftest.TOOL_PACKAGES) >= {"objdump", "as", "llvm-mca"}


def test_the_marks_are_registered_and_strict(pytestconfig):
    """pyproject.toml registers slow, perf and needs, and --strict-markers makes any other mark an error."""
    names = {line.split(":", 1)[0].split("(", 1)[0] for line in pytestconfig.getini("markers")}
    assert {"slow", "perf", "needs"} <= names
    assert "--strict-markers" in pytestconfig.getini("addopts")


# The core numerics that the fast loop (-m "not slow and not perf") keeps, as the
# module docstring of tests/conftest.py lists them.
FAST_CORE = {
    "test_ilc": ["test_first_three_iterations_match_numpy_reference", "test_substeps_match_numpy_reference",
                 "test_converging_run_matches_numpy_reference", "test_batch_equals_loop_of_single_runs",
                 "test_bea_tiny_eps_cuts_at_sample_one",
                 "test_co_box_hugging_the_start_cuts_at_sample_one_on_lowest_joint",
                 "test_huge_eps_and_box_never_cut", "test_push_at_known_sample_sets_j_star_and_freezes_learning"],
    "test_numpy_ref": ["test_dynamics_match_pinocchio", "test_rk4_fourth_order", "test_stop_rule_huge_feedforward",
                       "test_stop_rule_co_lowest_joint_at_sample_zero", "test_stop_rule_co_boundary_is_violation"],
    "test_pinocchio": ["test_matches_pinocchio", "test_jit_vmap_forward_dynamics_matches_batched"],
    "test_integrate": ["test_measured_order_is_four_on_exact_solution"],
}


@pytest.mark.parametrize("module", sorted(FAST_CORE))
def test_the_fast_loop_keeps_the_core_numerics(module):
    import importlib

    mod = importlib.import_module(f"tests.{module}")
    module_marks = getattr(mod, "pytestmark", [])
    module_marks = module_marks if isinstance(module_marks, list) else [module_marks]
    for name in FAST_CORE[module]:
        marks = {m.name for m in module_marks + getattr(getattr(mod, name), "pytestmark", [])}
        assert not marks & {"slow", "perf"}, (module, name, marks)
