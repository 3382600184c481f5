"""Errors caused by what the user gave us: printed as one message, exit code 2."""


class UserError(Exception):
    exit_code = 2
