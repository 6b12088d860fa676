#!/usr/bin/env python3
"""embed.py PAGE.html OUT.cpp: the page as a C++ string (viewer/server.cpp)."""
import sys

text = open(sys.argv[1], encoding="utf-8").read()
delim = "vplane_page"
if ")" + delim + '"' in text:
    sys.exit(f"{sys.argv[1]}: contains the raw-string delimiter )" + delim)
with open(sys.argv[2], "w", encoding="utf-8") as out:
    out.write("// Generated from viewer/page.html by viewer/embed.py.\n")
    out.write("namespace vplane::viewer {\n")
    out.write("extern const char page_html[];\n")
    # Raw-string pieces of at most 16 KiB each, concatenated by the compiler.
    out.write("const char page_html[] =\n")
    step = 16000
    for i in range(0, len(text), step):
        out.write(f'R"{delim}({text[i:i + step]}){delim}"\n')
    out.write(";\n}  // namespace vplane::viewer\n")
