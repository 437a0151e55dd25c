#!/usr/bin/python3
"""check_links.py [FILE.md ...] -> exit 1 if a relative link or an anchor does not resolve.

Default: README.md and every docs/*.md. Checks [text](target) and ![alt](target) links that are
not URLs: the file (or folder) must exist in the repository, and a #fragment must be a heading
of the target file (GitHub's anchors: lower case, punctuation dropped, spaces to hyphens)."""
import glob
import os
import re
import sys

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^\s*```")


def anchors(path):
    out, seen, fenced = set(), {}, False
    for line in open(path, encoding="utf-8"):
        if FENCE.match(line):
            fenced = not fenced
        if fenced or not line.startswith("#"):
            continue
        text = line.lstrip("#").strip().lower()
        slug = re.sub(r"[^\w\- ]", "", text).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else "{}-{}".format(slug, n))
    return out


def links(path):
    fenced = False
    for no, line in enumerate(open(path, encoding="utf-8"), 1):
        if FENCE.match(line):
            fenced = not fenced
        if fenced:
            continue
        for target in LINK.findall(re.sub(r"`[^`]*`", "", line)):
            yield no, target


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    files = sys.argv[1:] or [os.path.join(root, "README.md")] + sorted(glob.glob(os.path.join(root, "docs", "*.md")))
    bad = 0
    for f in files:
        for no, target in links(f):
            if re.match(r"^[a-z]+:", target):
                continue  # a URL: not checked (no network)
            name, _, frag = target.partition("#")
            dest = os.path.normpath(os.path.join(os.path.dirname(f), name)) if name else f
            if not os.path.exists(dest):
                print("{}:{}: {}: no such file".format(os.path.relpath(f, root), no, target))
                bad += 1
            elif frag and (not dest.endswith(".md") or frag not in anchors(dest)):
                print("{}:{}: {}: no such heading".format(os.path.relpath(f, root), no, target))
                bad += 1
    print("check_links: {} file(s), {} broken link(s)".format(len(files), bad))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
