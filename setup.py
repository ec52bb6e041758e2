"""Build hook: the top-level `config/` folder (the one source of truth for the built-in
vehicles, controllers, scenarios and service configs) ships in the wheel as
`flightctl/_config`, where `flightctl.config.builtin_config_dir()` finds it through
importlib.resources. Everything else is declared in pyproject.toml."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

CONFIG = Path(__file__).resolve().parent / "config"


class BuildPyWithConfig(build_py):
    def run(self):
        super().run()
        if not self.editable_mode:  # an editable install reads config/ in place
            target = Path(self.build_lib) / "flightctl" / "_config"
            shutil.copytree(CONFIG, target, dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("*~", ".*"))


setup(cmdclass={"build_py": BuildPyWithConfig})
