#!/usr/bin/env python3
"""Fails when a function in the project's C++ sources is longer than the limit.

    deploy/check-function-length.py [--max-lines 120] [--list N] [PATH...]

PATH defaults to the library folders (common/ env/ idl/ actor/ learner/; tests and generated
code aside). A function's length is its physical lines, from the first line of its signature to
its closing brace, comments and blank lines included; a lambda is part of the function that
holds it, and a lambda or initializer at namespace scope counts as a function of its own.
The scanner is lexical, not a compiler: it strips comments, string and character literals
(raw strings included) and preprocessor lines, then reads braces. At namespace or class scope a `{` opens a function
body when the text before it (since the last `;`, `{` or `}`) has a parameter list and is not
a namespace, class, struct, union or enum head, nor an initializer (`= {`). `--list N` prints the N longest functions.
Exit status: 0 when every function fits, 1 when one does not (each named as file:line), 2 on a
usage error.
"""
import argparse
import os
import re
import subprocess
import sys

DEFAULT_DIRS = ["common", "env", "idl", "actor", "learner"]
SCOPE_HEAD = re.compile(r"\b(namespace|class|struct|union|enum)\b")


def strip(text):
    """Returns text with comments and literals blanked (newlines kept, so lines still count)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "#" and text[text.rfind("\n", 0, i) + 1:i].strip() == "":
            # A preprocessor line (continuations included) is no code to the scanner.
            j = i
            while True:
                j = text.find("\n", j)
                if j < 0 or text[j - 1] != "\\":
                    break
                j += 1
            j = n if j < 0 else j
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif c == "R" and text.startswith('R"', i) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            k = text.find("(", i + 2)
            delim = text[i + 2:k]
            end = text.find(")" + delim + '"', k)
            end = n if end < 0 else end + len(delim) + 2
            out.append('""' + "\n" * text.count("\n", i, end))
            i = end
        elif c == '"' or (c == "'" and not (i > 0 and text[i - 1].isalnum())):
            # A digit separator (1'000) is not a character literal: the check above skips it.
            j = i + 1
            while j < n and text[j] != c:
                j += 2 if text[j] == "\\" else 1
            out.append(c + c)
            i = j + 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def functions(path):
    """Yields (name, first line, last line) of each function body in a C++ file."""
    with open(path, encoding="utf-8", errors="replace") as f:
        code = strip(f.read())
    stack = []  # for each open brace: "scope", "function" or "inner"
    head_start = 0  # where the text before the next brace at this level starts
    line = 1
    opened = []  # (name, first line) of the function being read
    in_function = 0
    for i, c in enumerate(code):
        if c == "\n":
            line += 1
        elif c == "{":
            if in_function:
                stack.append("inner")
                continue
            head = code[head_start:i]
            initializer = re.search(r"=\s*$", head) is not None  # `T x[] = {`: data, no code
            if "(" in head and not initializer and not SCOPE_HEAD.search(head.split("(")[0]):
                name_match = re.search(r"([~\w:<>,\s]*?)\s*\(", head)
                name = name_match.group(1).split()[-1] if name_match and name_match.group(1).split() else "?"
                lead = len(head) - len(head.lstrip())
                first = line - code.count("\n", head_start + lead, i)
                opened.append((name, first))
                stack.append("function")
                in_function = 1
            else:
                stack.append("scope")
            head_start = i + 1
        elif c == "}":
            kind = stack.pop() if stack else "scope"
            if kind == "function":
                name, first = opened.pop()
                in_function = 0
                yield name, first, line
            if not in_function:
                head_start = i + 1
        elif c == ";" and not in_function:
            head_start = i + 1


def tracked_sources(paths):
    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True)
    files = []
    if root.returncode == 0:
        listed = subprocess.run(["git", "ls-files", "--", *paths], capture_output=True, text=True,
                                cwd=root.stdout.strip())
        files = [os.path.join(root.stdout.strip(), f) for f in listed.stdout.split()]
    else:
        for p in paths:
            for d, _, names in os.walk(p):
                files += [os.path.join(d, f) for f in names]
    return sorted(f for f in files if f.endswith((".cc", ".h", ".cpp", ".hpp")))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-lines", type=int, default=120)
    parser.add_argument("--list", type=int, default=0, metavar="N")
    parser.add_argument("paths", nargs="*")
    args = parser.parse_args()
    if args.max_lines < 1:
        parser.error("--max-lines must be at least 1")
    paths = args.paths or DEFAULT_DIRS
    found = []
    for path in tracked_sources(paths):
        rel = os.path.relpath(path)
        for name, first, last in functions(path):
            found.append((last - first + 1, rel, first, name))
    found.sort(key=lambda f: (-f[0], f[1], f[2]))
    for length, rel, first, name in found[: args.list]:
        print(f"{length:5d}  {rel}:{first}  {name}")
    long = [f for f in found if f[0] > args.max_lines]
    for length, rel, first, name in long:
        print(f"{rel}:{first}: {name} is {length} lines, over the limit of {args.max_lines}",
              file=sys.stderr)
    if long:
        print(f"check-function-length: {len(long)} function(s) over {args.max_lines} lines; "
              "split them (deploy/check-function-length.py)", file=sys.stderr)
        return 1
    print(f"check-function-length: {len(found)} functions, none over {args.max_lines} lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
