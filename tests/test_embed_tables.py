"""scripts/embed_tables.py: the tables REPORT.md and README.md embed are those of their files."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("embed_tables", ROOT / "scripts" / "embed_tables.py")
embed_tables = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(embed_tables)

TABLE = "Basis: one line.\n\n| claim | verdict |\n| --- | --- |\n| A lower TM (A) | undecided |\n| faster (A) | held |\n\nnote\n"


@pytest.fixture
def root(tmp_path):
    (tmp_path / "t.md").write_text(TABLE)
    (tmp_path / "p.json").write_text(json.dumps({"git": {"commit": "abc123"}}))
    return tmp_path


def test_embed_replaces_a_stale_body_with_the_file(root):
    doc = "# R\n<!-- from t.md -->\nold table\n<!-- end -->\ntext\n"
    assert embed_tables.stale_blocks(doc, root=root) == ["t.md"]
    new = embed_tables.embed(doc, root=root)
    assert new == f"# R\n<!-- from t.md -->\n{TABLE.strip()}\n<!-- end -->\ntext\n"
    assert embed_tables.stale_blocks(new, root=root) == []
    assert embed_tables.embed(new, root=root) == new  # idempotent


def test_rows_keep_the_header_and_the_matching_rows_only(root):
    doc = '<!-- from t.md rows="lower TM" -->x<!-- end -->'
    assert embed_tables.embed(doc, root=root) == (
        '<!-- from t.md rows="lower TM" -->\n| claim | verdict |\n| --- | --- |\n| A lower TM (A) | undecided |\n<!-- end -->')
    with pytest.raises(ValueError, match='t.md: no table row matches'):
        embed_tables.embed('<!-- from t.md rows="slower" --><!-- end -->', root=root)


def test_a_json_field_embeds_inline(root):
    doc = 'commit <!-- from p.json field="git.commit" -->?<!-- end -->.'
    assert embed_tables.embed(doc, root=root) == 'commit <!-- from p.json field="git.commit" -->abc123<!-- end -->.'
    with pytest.raises(ValueError, match="no field 'git.hash'"):
        embed_tables.embed('<!-- from p.json field="git.hash" --><!-- end -->', root=root)


def test_a_malformed_marker_is_an_error_not_skipped(root):
    with pytest.raises(ValueError, match="line 2: '<!-- from t.md rows=lower -->' opens no block"):
        embed_tables.stale_blocks("x\n<!-- from t.md rows=lower -->\n<!-- end -->", root=root)


def test_a_missing_file_is_named(root):
    with pytest.raises(FileNotFoundError, match="gone.md"):
        embed_tables.embed("<!-- from gone.md --><!-- end -->", root=root)


@pytest.mark.parametrize("document", embed_tables.DOCUMENTS)
def test_every_embedded_block_equals_its_file(document):
    text = (ROOT / document).read_text()
    assert embed_tables.BLOCK.search(text), f"{document} embeds no result file"
    assert embed_tables.stale_blocks(text) == [], f"{document} is stale: python scripts/embed_tables.py"
