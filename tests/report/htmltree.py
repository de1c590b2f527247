"""A minimal DOM of an HTML file (html.parser), enough for the report's tests to read it as a reader would."""

from __future__ import annotations

from dataclasses import dataclass, field
from html.parser import HTMLParser

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}


@dataclass
class Node:
    tag: str
    attrs: dict[str, str] = field(default_factory=dict)
    children: list[Node | str] = field(default_factory=list)

    def iter(self, tag: str | None = None):
        """This node and every node below it (document order), those named *tag* if given."""
        if tag is None or self.tag == tag:
            yield self
        for c in self.children:
            if isinstance(c, Node):
                yield from c.iter(tag)

    def find(self, tag: str | None = None, **attrs: str) -> Node | None:
        for n in self.iter(tag):
            if all(n.attrs.get(k.rstrip("_")) == v for k, v in attrs.items()):
                return n
        return None

    def classes(self) -> set[str]:
        return set(self.attrs.get("class", "").split())

    @property
    def text(self) -> str:
        return "".join(c if isinstance(c, str) else c.text for c in self.children)

    def rows(self) -> list[list[str]]:
        """A table's rows as cell texts (header row included)."""
        return [[c.text.strip() for c in tr.children if isinstance(c, Node) and c.tag in ("td", "th")]
                for tr in self.iter("tr")]


class _Builder(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.root = Node("#document")
        self.stack = [self.root]
        self.errors: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        node = Node(tag, {k: v or "" for k, v in attrs})
        self.stack[-1].children.append(node)
        if tag not in VOID:
            self.stack.append(node)

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.stack[-1].children.append(Node(tag, {k: v or "" for k, v in attrs}))

    def handle_endtag(self, tag: str) -> None:
        if tag in VOID:
            return
        if self.stack[-1].tag != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1].tag}>")
            while len(self.stack) > 1 and self.stack[-1].tag != tag:
                self.stack.pop()
        if len(self.stack) > 1:
            self.stack.pop()

    def handle_data(self, data: str) -> None:
        self.stack[-1].children.append(data)


def parse(text: str) -> tuple[Node, list[str]]:
    """The document and the nesting errors found (an element closed by another's end tag, or left open)."""
    b = _Builder()
    b.feed(text)
    b.close()
    errors = b.errors + [f"<{n.tag}> not closed" for n in b.stack[1:]]
    return b.root, errors


def document(path) -> Node:  # type: ignore[no-untyped-def]
    """The parsed HTML file, asserting it nests correctly."""
    doc, errors = parse(path.read_text(encoding="utf-8"))
    assert not errors, errors[:5]
    return doc


def section(doc: Node, key: str) -> Node:
    """The report section ``<section id=key>``, asserting it is there."""
    sec = doc.find("section", id=key)
    assert sec is not None, f"no section {key!r}"
    return sec
