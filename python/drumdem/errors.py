"""User-facing errors: one line naming the key, the value and the rule; exit code 2."""


class InputError(Exception):
    """Bad input (config key, command-line value, file). The CLI prints it on one line and
    exits with status 2; nothing already computed is touched."""

    exit_code = 2

    def __init__(self, key, value, rule):
        self.key, self.value, self.rule = key, value, rule
        super().__init__(f"{key} = {value!r}: {rule}")
