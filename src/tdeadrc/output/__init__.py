"""Writing results: atomic files (``files``), Markdown tables and report parts
(``tables``), figures of time responses (``figures``) and the margins report in words
(``margintext``).  A leaf: imports nothing else of
tdeadrc, and every other subpackage may use it.
"""
