import base64
import re

from jaxcal.report.html import markdown_to_html, write_html

PNG = (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x06\x00\x00"
       b"\x00\x1f\x15\xc4\x89\x00\x00\x00\rIDATx\x9cc\xf8\x0f\x00\x00\x01\x01\x00\x05\x18\xd8N"
       b"\x00\x00\x00\x00IEND\xaeB`\x82")


def body(page):
    return page.split("<body>", 1)[1]


def test_page_is_self_contained_with_inline_css(tmp_path):
    page = markdown_to_html("# Title\n\ntext", tmp_path, "Quality <report>")
    assert page.startswith("<!DOCTYPE html>")
    assert "<style>" in page and "<title>Quality &lt;report&gt;</title>" in page
    assert "<link" not in page and "<script" not in page and "http" not in page


def test_headings_paragraphs_bold_and_code(tmp_path):
    md = "# One\n## Two\n### Three\n\nfirst line\nsecond **bold** and `x<y`\n\nnext"
    b = body(markdown_to_html(md, tmp_path, "t"))
    assert '<h1 id="one">One</h1>' in b and "<h2" in b and "<h3" in b
    assert "<p>first line second <strong>bold</strong> and <code>x&lt;y</code></p>" in b
    assert "<p>next</p>" in b


def test_table_with_header_separator_and_alignment(tmp_path):
    md = "| image | RMS (px) |\n|:---|---:|\n| `IMG_1` | 0.41 |\n| **IMG_2** | 0.52 |\n\nafter"
    b = body(markdown_to_html(md, tmp_path, "t"))
    assert "<thead><tr><th style=\"text-align:left\">image</th>" in b
    assert '<th style="text-align:right">RMS (px)</th>' in b
    rows = re.findall(r"<tr>(.*?)</tr>", b.split("<tbody>")[1])
    assert len(rows) == 2
    assert "<code>IMG_1</code>" in rows[0] and "0.41" in rows[0]
    assert "<strong>IMG_2</strong>" in rows[1]
    assert "<p>after</p>" in b


def test_list(tmp_path):
    b = body(markdown_to_html("intro\n\n- one\n- two `c`\n  - nested\n- three\n", tmp_path, "t"))
    assert "<ul><li>one</li><li>two <code>c</code><ul><li>nested</li></ul></li>" \
           "<li>three</li></ul>" in b


def test_fenced_code_is_escaped_verbatim(tmp_path):
    b = body(markdown_to_html("```\n# not a heading\n**a** <b> & c\n```\n", tmp_path, "t"))
    assert "<pre><code># not a heading\n**a** &lt;b&gt; &amp; c</code></pre>" in b
    assert "<h1" not in b and "<strong>" not in b


def test_image_is_embedded_as_a_data_uri(tmp_path):
    (tmp_path / "figs").mkdir()
    (tmp_path / "figs" / "field.png").write_bytes(PNG)
    b = body(markdown_to_html("![Residual field](figs/field.png)", tmp_path, "t"))
    m = re.search(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)" alt="Residual field">', b)
    assert m is not None
    assert base64.b64decode(m.group(1)) == PNG
    assert "figs/field.png" not in b


def test_missing_image_becomes_a_paragraph_saying_so(tmp_path):
    b = body(markdown_to_html("![Overlap map](overlap.png)\n", tmp_path, "t"))
    assert '<p class="missing">Missing image: Overlap map (overlap.png)</p>' in b
    assert "<img" not in b
    b = body(markdown_to_html("![remote](http://example.com/a.png)", tmp_path, "t"))
    assert "<img" not in b and "Missing image" in b


def test_html_in_text_is_escaped(tmp_path):
    md = "# <script>alert(1)</script>\n\na < b & \"c\" <i>x</i>\n\n| <b> | x |\n|---|---|\n| & | y |"
    b = body(markdown_to_html(md, tmp_path, "t"))
    assert "<script>" not in b and "<i>" not in b and "<b>" not in b
    assert "&lt;script&gt;" in b and "a &lt; b &amp; &quot;c&quot; &lt;i&gt;x&lt;/i&gt;" in b
    assert "<th>&lt;b&gt;</th>" in b and "<td>&amp;</td>" in b


def test_write_html_writes_the_page(tmp_path):
    (tmp_path / "a.png").write_bytes(PNG)
    out = write_html(tmp_path / "out" / "report.html", "# R\n\n![a](a.png)", tmp_path, "R")
    assert out == tmp_path / "out" / "report.html"
    text = out.read_text(encoding="utf-8")
    assert text == markdown_to_html("# R\n\n![a](a.png)", tmp_path, "R")
    assert "data:image/png;base64," in text
