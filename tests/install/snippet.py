"""Prints the first ```LANG code block under the Markdown heading that contains TITLE, so that the
documentation's snippets are the code the tests build and run. Usage: snippet.py PAGE.md TITLE LANG"""
import re
import sys

readme, title, lang = sys.argv[1:4]
text = open(readme, encoding="utf-8").read()
heading = re.search(r"^#+ .*" + re.escape(title) + r".*$", text, re.M)
if not heading:
    sys.exit(f"snippet.py: no heading with '{title}' in {readme}")
block = re.compile(r"^```" + re.escape(lang) + r"\n(.*?)^```", re.M | re.S).search(text, heading.end())
if not block:
    sys.exit(f"snippet.py: no ```{lang} block after '{title}'")
sys.stdout.write(block.group(1))
