"""Loaded by ``make test`` with ``-p tests._skip_iri_plugin``, before pytest's other plugins.

nbval's plugin imports nbformat when pytest loads it, before any conftest.py runs, and nbformat's
import builds jsonschema's IRI grammar (``rfc3987_syntax`` compiles a Lark parser: ~2.7 s of CPU
in each of the session's three processes, measured). A ``-p`` plugin is imported earlier, in the
controller and in every xdist worker, so the grammar is skipped there as tests/conftest.py skips
it for the notebook runs (:func:`formation_lib.runner.skip_iri_grammar`; the notebook schemas
use no ``format`` keyword, so nothing nbval or a test checks changes).
"""

from formation_lib.runner import skip_iri_grammar

skip_iri_grammar()
