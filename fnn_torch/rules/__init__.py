"""Expert rule bases as data: readable rule tables parsed into consequent tables for the fuzzy networks."""

from fnn_torch.rules.parse import RuleBase, RuleError, load_rule_base, parse_rule_base, parse_rule_bases

__all__ = ["RuleBase", "RuleError", "load_rule_base", "parse_rule_base", "parse_rule_bases"]
