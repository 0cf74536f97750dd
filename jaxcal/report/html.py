"""A self-contained HTML page from the Markdown jaxcal writes (standard library only).

The subset: `#`/`##`/`###` headings, paragraphs, `-` (and `1.`) lists, pipe tables (a header
row, then a `---` separator row), `**bold**`, `` `code` ``, fenced code blocks, links, and
images `![alt](file.png)`. Images are read from `base_dir` and embedded as base64 data URIs, so
the page has no external resources and can be mailed or archived as one file; an image that
cannot be read becomes a paragraph saying it is missing. All text is HTML-escaped.
"""

from __future__ import annotations

import base64
import html
import os
import re
from pathlib import Path

from .._fileio import atomic_write_text

_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; color: #222;
       max-width: 1100px; margin: 2em auto; padding: 0 1.5em; line-height: 1.45; }
h1 { border-bottom: 2px solid #ccc; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #ddd; padding-bottom: .15em; margin-top: 1.6em; }
h3 { margin-top: 1.3em; }
code { font-family: Menlo, Consolas, "DejaVu Sans Mono", monospace; font-size: .9em;
       background: #f3f3f3; padding: .05em .3em; border-radius: 3px; }
pre { background: #f6f6f6; border: 1px solid #e2e2e2; padding: .8em 1em; overflow-x: auto;
      border-radius: 4px; }
pre code { background: none; padding: 0; }
table { border-collapse: collapse; margin: .8em 0; font-size: .92em; }
th, td { border: 1px solid #d0d0d0; padding: .25em .6em; }
th { background: #f0f0f0; }
tr:nth-child(even) td { background: #fafafa; }
figure { margin: 1em 0; }
img { max-width: 100%; height: auto; }
figcaption { font-size: .9em; color: #555; }
.missing { color: #a00; font-style: italic; }
"""

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".gif": "image/gif",
         ".svg": "image/svg+xml", ".webp": "image/webp"}

_IMG = r"!\[([^\]]*)\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)"
_INLINE = re.compile(
    r"(?P<code>`+)(?P<codetext>.+?)(?P=code)"
    r"|(?P<img>" + _IMG + r")"
    r"|\[(?P<ltext>[^\]]+)\]\((?P<href>[^)\s]+)\)"
    r"|\*\*(?P<bold>.+?)\*\*"
)
_IMG_ONLY = re.compile(r"^\s*" + _IMG + r"\s*$")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_ITEM = re.compile(r"^(\s*)([-*+]|\d+[.)])\s+(.*)$")
_FENCE = re.compile(r"^\s*(```+|~~~+)\s*([\w+-]*)\s*$")
_SEP_CELL = re.compile(r"^\s*:?-+:?\s*$")


def _esc(text: str) -> str:
    return html.escape(text, quote=True)


def _image_src(src: str, base_dir) -> str | None:
    """A data URI for image `src` relative to base_dir, or None if it cannot be embedded."""
    if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", src):  # http:, file:, data: ...: not embedded
        return None
    p = Path(base_dir) / src
    mime = _MIME.get(p.suffix.lower())
    try:
        data = p.read_bytes()
    except OSError:
        return None
    if mime is None:
        return None
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


def _missing(alt: str, src: str) -> str:
    return f"Missing image: {_esc(alt or src)} ({_esc(src)})"


def _inline(text: str, base_dir) -> str:
    """Escape `text` and render code spans, images, links and bold."""
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(_esc(text[pos:m.start()]))
        pos = m.end()
        if m.group("code"):
            out.append(f"<code>{_esc(m.group('codetext').strip())}</code>")
        elif m.group("img"):
            alt, src = m.group(3), m.group(4)
            uri = _image_src(src, base_dir)
            out.append(f'<img src="{uri}" alt="{_esc(alt)}">' if uri else
                       f'<span class="missing">[{_missing(alt, src)}]</span>')
        elif m.group("ltext") is not None:
            href = m.group("href")
            label = _inline(m.group("ltext"), base_dir)
            safe = not re.match(r"^\s*(javascript|vbscript|data):", href, re.I)
            out.append(f'<a href="{_esc(href)}">{label}</a>' if safe else label)
        else:
            out.append(f"<strong>{_inline(m.group('bold'), base_dir)}</strong>")
    out.append(_esc(text[pos:]))
    return "".join(out)


def _split_row(line: str) -> list[str]:
    """Cells of a pipe-table row; `\\|` and pipes inside code spans do not split."""
    s = line.strip()
    if s.startswith("|"):
        s = s[1:]
    if s.endswith("|") and not s.endswith("\\|"):
        s = s[:-1]
    cells, cur, in_code = [], [], False
    i = 0
    while i < len(s):
        ch = s[i]
        if ch == "\\" and i + 1 < len(s) and s[i + 1] == "|":
            cur.append("|")
            i += 2
            continue
        if ch == "`":
            in_code = not in_code
        if ch == "|" and not in_code:
            cells.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
        i += 1
    cells.append("".join(cur).strip())
    return cells


def _is_table_start(lines, i) -> bool:
    if i + 1 >= len(lines) or "|" not in lines[i]:
        return False
    sep = lines[i + 1]
    if "|" not in sep and "-" not in sep:
        return False
    cells = _split_row(sep)
    return bool(cells) and all(_SEP_CELL.match(c) for c in cells)


def _table(rows: list[str], base_dir) -> str:
    head = _split_row(rows[0])
    align = []
    for c in _split_row(rows[1]):
        c = c.strip()
        align.append("center" if c.startswith(":") and c.endswith(":") else
                     "right" if c.endswith(":") else "left" if c.startswith(":") else None)

    def cell(tag, text, k):
        a = align[k] if k < len(align) else None
        style = f' style="text-align:{a}"' if a else ""
        return f"<{tag}{style}>{_inline(text, base_dir)}</{tag}>"

    out = ["<table>", "<thead><tr>" + "".join(cell("th", c, k) for k, c in enumerate(head))
           + "</tr></thead>", "<tbody>"]
    for r in rows[2:]:
        cells = _split_row(r)
        cells += [""] * (len(head) - len(cells))
        out.append("<tr>" + "".join(cell("td", c, k) for k, c in enumerate(cells)) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _list(items: list[tuple[int, str, str]], base_dir) -> str:
    """Nested lists from (indent, marker, text) items; deeper indent opens a sub-list."""
    out: list[str] = []
    stack: list[tuple[int, str]] = []  # (indent, tag)
    for indent, marker, text in items:
        tag = "ul" if marker in "-*+" else "ol"
        while stack and indent < stack[-1][0]:
            out.append(f"</li></{stack.pop()[1]}>")
        if stack and indent == stack[-1][0]:
            out.append("</li>")
            if tag != stack[-1][1]:
                out.append(f"</{stack.pop()[1]}>")
        if not stack or indent > stack[-1][0]:
            out.append(f"<{tag}>")
            stack.append((indent, tag))
        out.append(f"<li>{_inline(text, base_dir)}")
    while stack:
        out.append(f"</li></{stack.pop()[1]}>")
    return "".join(out)


def _slug(text: str, used: set) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    slug, k = base, 2
    while slug in used:
        slug, k = f"{base}-{k}", k + 1
    used.add(slug)
    return slug


def _body(markdown_text: str, base_dir) -> str:
    lines = markdown_text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    out: list[str] = []
    para: list[str] = []
    used: set = set()

    def flush_para():
        if para:
            text = " ".join(s.strip() for s in para)
            para.clear()
            m = _IMG_ONLY.match(text)
            if m:
                alt, src = m.group(1), m.group(2)
                uri = _image_src(src, base_dir)
                if uri is None:
                    out.append(f'<p class="missing">{_missing(alt, src)}</p>')
                else:
                    cap = f"<figcaption>{_esc(alt)}</figcaption>" if alt else ""
                    out.append(f'<figure><img src="{uri}" alt="{_esc(alt)}">{cap}</figure>')
            else:
                out.append(f"<p>{_inline(text, base_dir)}</p>")

    i = 0
    while i < len(lines):
        line = lines[i]
        fence = _FENCE.match(line)
        if fence:
            flush_para()
            mark, lang = fence.group(1), fence.group(2)
            code, i = [], i + 1
            while i < len(lines) and not lines[i].strip().startswith(mark):
                code.append(lines[i])
                i += 1
            cls = f' class="language-{_esc(lang)}"' if lang else ""
            out.append(f"<pre><code{cls}>{_esc(chr(10).join(code))}</code></pre>")
            i += 1  # the closing fence (or the end)
            continue
        if not line.strip():
            flush_para()
            i += 1
            continue
        head = _HEADING.match(line)
        if head:
            flush_para()
            level = min(len(head.group(1)), 6)
            text = head.group(2)
            out.append(f'<h{level} id="{_slug(text, used)}">{_inline(text, base_dir)}</h{level}>')
            i += 1
            continue
        if re.match(r"^\s*(-{3,}|\*{3,}|_{3,})\s*$", line) and not para:
            out.append("<hr>")
            i += 1
            continue
        if _is_table_start(lines, i):
            flush_para()
            rows = [lines[i], lines[i + 1]]
            i += 2
            while i < len(lines) and lines[i].strip() and "|" in lines[i]:
                rows.append(lines[i])
                i += 1
            out.append(_table(rows, base_dir))
            continue
        item = _ITEM.match(line)
        if item and (not para or not item.group(2)[0].isdigit()):
            flush_para()
            items = []
            while i < len(lines):
                m = _ITEM.match(lines[i])
                if m:
                    items.append((len(m.group(1).expandtabs(4)), m.group(2), m.group(3)))
                elif lines[i].strip() and lines[i][:1] in (" ", "\t") and items:
                    ind, mk, txt = items[-1]  # continuation of the previous item
                    items[-1] = (ind, mk, f"{txt} {lines[i].strip()}")
                else:
                    break
                i += 1
            out.append(_list(items, base_dir))
            continue
        para.append(line)
        i += 1
    flush_para()
    return "\n".join(out)


def markdown_to_html(markdown_text: str, base_dir: str | os.PathLike, title: str) -> str:
    """One self-contained HTML page (inline CSS, images as data URIs read from `base_dir`)."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{_esc(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            f"{_body(markdown_text, base_dir)}\n</body>\n</html>\n")


def write_html(path: str | os.PathLike, markdown_text: str, base_dir: str | os.PathLike,
               title: str) -> Path:
    """Write `markdown_to_html(markdown_text, base_dir, title)` to `path` atomically."""
    atomic_write_text(path, markdown_to_html(markdown_text, base_dir, title))
    return Path(path)
