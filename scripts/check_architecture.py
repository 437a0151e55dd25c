#!/usr/bin/python3
"""check_architecture.py -> exit 1 if docs/architecture.md does not name a source file or a script.

Every C++ source (.cpp, .hpp, .h) and Python or shell file under solver/ protocol/ perception/ config/ app/
daemon/ sim/ bridge/ bench/, and every file in scripts/, that exists in the tree must be named
on the page by its path: `folder/name.ext`, or `folder/stem.*` for a .cpp / .hpp pair (or any
files sharing the stem). Only files that exist are asked for, so the page may already name a
file another branch adds."""
import os
import re
import sys

FOLDERS = ["solver", "protocol", "perception", "config", "app", "daemon", "sim", "bridge", "bench"]
SOURCE = (".cpp", ".hpp", ".h", ".py", ".sh")


def wanted(root):
    for folder in FOLDERS:
        for dirpath, _, files in os.walk(os.path.join(root, folder)):
            for f in files:
                if f.endswith(SOURCE):
                    yield os.path.relpath(os.path.join(dirpath, f), root)
    for f in os.listdir(os.path.join(root, "scripts")):
        if os.path.isfile(os.path.join(root, "scripts", f)) and not f.endswith(".pyc"):
            yield "scripts/" + f


def named(page, path):
    folder, name = os.path.split(path)
    stem = name.split(".", 1)[0]
    edge = r"(?<![\w/.-])"
    return re.search(edge + re.escape(path) + r"(?![\w.-])", page) or \
        re.search(edge + re.escape(folder + "/" + stem) + r"\.\*", page)


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    page = open(os.path.join(root, "docs", "architecture.md"), encoding="utf-8").read()
    files = sorted(set(wanted(root)))
    missing = [f for f in files if not named(page, f)]
    for f in missing:
        print("docs/architecture.md does not name {} (add it to its folder's list, with what it owns)".format(f))
    print("check_architecture: {} file(s), {} not named".format(len(files), len(missing)))
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
