"""`flightctl config list|show|copy`: the built-in configuration and where it comes from."""

from __future__ import annotations

import shutil
from pathlib import Path

from flightctl.config import CONFIG_DIR, CONFIG_FOLDERS, ConfigError, builtin_names, load_yaml

KINDS = {"vehicles": "vehicle", "controllers": "controller", "scenarios": "scenario",
         "": "service"}


def add_config(sub) -> None:
    p = sub.add_parser("config", help="list, show or copy the built-in configuration",
                       description="list, show or copy the built-in vehicles, controllers, "
                                   "scenarios and service configs")
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB",
                             help="list, show NAME or copy NAME DIR")
    verbs.add_parser("list", help="every built-in file, by kind, with its path")
    show = verbs.add_parser("show", help="print one built-in file")
    show.add_argument("name", metavar="NAME",
                      help="e.g. track-A, iris_sim, flightctl (or scenarios/track-A)")
    copy = verbs.add_parser("copy", help="copy one built-in file into DIR to edit")
    copy.add_argument("name", metavar="NAME", help="as for show")
    copy.add_argument("dir", metavar="DIR", help="folder to copy into (created if missing)")
    copy.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=cmd_config)


def find_builtin(name: str) -> Path:
    """The built-in file NAME ("track-A", "scenarios/track-A", "flightctl.yaml")."""
    stem = name.removesuffix(".yaml").removesuffix(".yml")
    folder, _, stem = stem.rpartition("/")
    folders = [folder] if folder else ["", *CONFIG_FOLDERS]
    found = [CONFIG_DIR / f / f"{stem}.yaml" for f in folders
             if (CONFIG_DIR / f / f"{stem}.yaml").is_file()]
    if not found:
        raise ConfigError(f"config: no built-in named '{name}' (see `flightctl config list`)")
    if len(found) > 1:
        options = ", ".join(str(p.relative_to(CONFIG_DIR).with_suffix("")) for p in found)
        raise ConfigError(f"config: '{name}' is ambiguous: {options}")
    return found[0]


def cmd_config(args) -> int:
    if args.verb == "list":
        print(f"built-in configuration in {CONFIG_DIR}")
        for folder, kind in KINDS.items():
            print(f"{kind}s ({folder or '.'}/):")
            for name in builtin_names(folder):
                path = CONFIG_DIR / folder / f"{name}.yaml"
                about = load_yaml(path).get("description", "") if folder == "scenarios" else ""
                print(f"  {name:<22} {about}".rstrip())
        return 0
    path = find_builtin(args.name)
    if args.verb == "show":
        print(f"# built-in {path.relative_to(CONFIG_DIR)}: {path}")
        print(path.read_text(), end="")
        return 0
    out_dir = Path(args.dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / path.name
    if target.exists() and not args.force:
        raise ConfigError(f"config copy: {target} exists (--force overwrites it)")
    shutil.copyfile(path, target)
    print(f"copied {path} to {target}")
    if path.parent.name == "scenarios":
        print(f"  fly it with: flightctl sim --scenario {target}")
    return 0
