"""Cache keys and case ids follow the code: an edit to the source that computes a result
gives new keys (the version number alone would not change)."""

from __future__ import annotations

from solver import provenance


def test_the_digest_changes_with_the_source_and_only_with_it(tmp_path, monkeypatch):
    (tmp_path / "dem").mkdir()
    (tmp_path / "dem" / "kernels.py").write_text("x = 1\n")
    (tmp_path / "setup.py").write_text("y = 2\n")
    monkeypatch.setattr(provenance, "ROOT", tmp_path)
    provenance.source_digest.cache_clear()
    first = provenance.source_digest("dem", "setup.py")
    provenance.source_digest.cache_clear()
    assert provenance.source_digest("dem", "setup.py") == first          # deterministic
    (tmp_path / "dem" / "kernels.py").write_text("x = 1.0\n")
    provenance.source_digest.cache_clear()
    assert provenance.source_digest("dem", "setup.py") != first          # an edit
    provenance.source_digest.cache_clear()


def test_bed_keys_and_case_ids_carry_the_digest(monkeypatch):
    from solver.cases import beds
    from solver.cases.run import resolve_case_path
    from solver.cases.schema import load_case
    from solver.sweep import spec as sweep_spec

    case = load_case(resolve_case_path("oscillating_pipe"))
    assert beds.bed_identity(case)["source"] == provenance.source_digest(
        *provenance.BED_SOURCE)
    key, cid = beds.bed_key(case), sweep_spec.case_id(case, 2)
    monkeypatch.setattr(beds, "source_digest", lambda *parts: "other")
    monkeypatch.setattr(sweep_spec, "source_digest", lambda *parts: "other")
    assert beds.bed_key(case) != key and sweep_spec.case_id(case, 2) != cid
