"""The configuration: the command-line check, the schema and its value rules, the variant registry, resume rules,
saved configs and the errors that safedrive reports in one line. Light: no torch."""
