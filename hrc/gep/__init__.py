"""Generalized Earley Parser (GEP): task grammars over frame-wise class probabilities.

sans-IO and numpy only. docs/gep.md.
"""

from hrc.gep.grammar import Grammar, builtin_grammar, load_grammar, parse_grammar
from hrc.gep.parser import OnlineParser, ParseResult, ParseState, parse, prefix_log_probs

__all__ = [
    "Grammar",
    "OnlineParser",
    "ParseResult",
    "ParseState",
    "builtin_grammar",
    "load_grammar",
    "parse",
    "parse_grammar",
    "prefix_log_probs",
]
