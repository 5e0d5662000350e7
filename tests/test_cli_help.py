"""The command line explains itself: every argument has help, every command's help ends with an
example that the parser accepts, and ``regsym --version`` prints the package's version."""

import argparse
import shlex
import subprocess
import sys

import pytest

import regsym
from regsym.cli.main import build_parser


def commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_every_argument_of_every_command_has_help():
    missing = [
        f"{name} {a.option_strings[-1] if a.option_strings else a.dest}"
        for name, command in commands().items()
        for a in command._actions
        if not isinstance(a, argparse._HelpAction) and not (a.help or "").strip()
    ]
    assert missing == []


@pytest.mark.parametrize("name", sorted(commands()))
def test_each_commands_help_ends_with_an_example_the_parser_accepts(name):
    text = commands()[name].format_help().rstrip()
    last = text.splitlines()[-1].strip()
    assert text.splitlines()[-2].strip() == "example:"
    argv = shlex.split(last, comments=True)
    assert argv[:2] == ["regsym", name]
    args = build_parser().parse_args(argv[1:])  # a usage error would exit 2 here
    assert args.command == name


def test_version_prints_the_packages_version():
    out = subprocess.run([sys.executable, "-m", "regsym", "--version"], capture_output=True, text=True)
    assert out.returncode == 0
    assert out.stdout.strip() == f"regsym {regsym.__version__}"
