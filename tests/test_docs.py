"""Pointers into docs/ stay valid: every `docs/NAME.md` that the code, the READMEs or the docs
name exists, and a section named with it ("docs/options.md, 'Which node is refined'") is a
heading or a bullet's lead-in there, so moving or renaming a section breaks here, not for a
reader following the pointer. So does every project file they name (`tests/test_train.py`),
and every flag the shell scripts pass a benchmark or the config: device time is scarce, so a
stale script breaks here, on the CPU."""

import dataclasses
import glob
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
POINTER = re.compile(r"docs/([a-z_]+\.md)`?(?:,\s*([\"'`])([^\"'`]+)\2)?")
"""docs/NAME.md, then optionally a section: its title's start in quotes, or a field of it in
backticks (`failure_rule`)."""


def _sources() -> list[str]:
    pats = ["beag_jax/*.py", "envs/*.py", "experiments/*.py", "benchmarks/*.py", "*.md",
            "benchmarks/*.md", "experiments/*.md", "docs/*.md"]
    return sorted({p for pat in pats for p in glob.glob(os.path.join(ROOT, pat))})


def _scripts() -> list[str]:
    """The device and experiment shell scripts."""
    return sorted(glob.glob(os.path.join(ROOT, "benchmarks/device/*.sh"))
                  + glob.glob(os.path.join(ROOT, "experiments/*.sh")))


def _sections(path: str) -> list[str]:
    """Headings' text and bullets' lead-ins ('- Compile time: ...' gives 'Compile time')."""
    out = []
    for line in open(path).read().splitlines():
        if line.startswith("#"):
            out.append(line.lstrip("#").strip())
        elif line.startswith("- ") and ":" in line:
            out.append(line[2:].split(":", 1)[0])
    return out


def _has(sections: list[str], quote: str, name: str) -> bool:
    if quote == "`":
        return any(f"`{name}`" in s for s in sections)
    return any(s.startswith(name) for s in sections)


def pointers() -> list[tuple[str, str, tuple[str, str] | None]]:
    found = []
    for src in _sources():
        text = " ".join(open(src).read().split())  # a pointer may wrap across lines
        text = text.replace('"""', "")  # a docstring's closing quotes are not a section name
        found += [(os.path.relpath(src, ROOT), m[1], m[3] and (m[2], m[3]))
                  for m in POINTER.finditer(text)]
    return found


def test_docs_pointers_name_existing_files_and_sections():
    found = pointers()
    assert len(found) >= 10, found  # the scan itself works: the code points into docs/
    bad = []
    for src, name, section in found:
        path = os.path.join(ROOT, "docs", name)
        if not os.path.exists(path):
            bad.append(f"{src}: docs/{name} does not exist")
        elif section and not _has(_sections(path), *section):
            bad.append(f"{src}: docs/{name} has no section {section[1]!r}")
    assert not bad, "\n".join(bad)


PROJECT_FILE = re.compile(r"\b((?:beag_jax|envs|experiments|benchmarks|tests|docs)/"
                          r"[A-Za-z0-9_/]+\.(?:py|sh|md))\b")


def test_named_project_files_exist():
    named = {(os.path.relpath(src, ROOT), m[1]) for src in _sources() + _scripts()
             for m in PROJECT_FILE.finditer(open(src).read())}
    assert len(named) >= 50, named  # the scan itself works
    missing = sorted(f"{src}: {path}" for src, path in named
                     if not os.path.exists(os.path.join(ROOT, path)))
    assert not missing, "\n".join(missing)


def test_a_missing_section_is_caught(tmp_path):
    doc = tmp_path / "d.md"
    doc.write_text("# Title\n\n## Where the grid starts: `x`\n\n- Compile time: rolled\n")
    sections = _sections(str(doc))
    assert _has(sections, '"', "Where the grid starts") and _has(sections, "'", "Compile time")
    assert _has(sections, "`", "x") and not _has(sections, "`", "y")
    assert not _has(sections, '"', "Where the refined nodes lie")
    m = POINTER.search("see (docs/options.md, 'Which node is refined') there")
    assert (m[1], m[2], m[3]) == ("options.md", "'", "Which node is refined")
    m = POINTER.search('`docs/planner_and_loop.md`, "Start-up". More')
    assert (m[1], m[3]) == ("planner_and_loop.md", "Start-up")


CONFIG_FLAG = re.compile(r"--config\.([a-z0-9_.-]+[a-z0-9])")


def _config_field(path: str) -> bool:
    """Does `graph.grid-origin` name a field of TrainConfig (through its nested configs)?"""
    from beag_jax.config import TrainConfig

    obj = TrainConfig()
    for part in path.replace("-", "_").split("."):
        if not (dataclasses.is_dataclass(obj)
                and part in {f.name for f in dataclasses.fields(obj)}):
            return False
        obj = getattr(obj, part)
    return True


def test_config_flags_in_scripts_and_docs_are_fields():
    """Every `--config.FIELD` that a script, the README or the docs pass names a TrainConfig
    field: a renamed or removed option breaks here, not in a device call (session 43's
    scripts still passed --config.learner-stream after the option had gone)."""
    files = (_scripts() + glob.glob(os.path.join(ROOT, "experiments/*.py"))
             + glob.glob(os.path.join(ROOT, "docs/*.md")) + [os.path.join(ROOT, "README.md")])
    named = {(os.path.relpath(f, ROOT), m[1]) for f in files
             for m in CONFIG_FLAG.finditer(open(f).read())}
    assert len(named) >= 10, named  # the scan itself works
    assert _config_field("graph.grid-origin") and not _config_field("learner-stream")
    bad = sorted(f"{src}: --config.{flag}" for src, flag in named if not _config_field(flag))
    assert not bad, "\n".join(bad)


BENCH = re.compile(r"benchmarks/(bench_\w+)\.py")
FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")
ARGUMENT = re.compile(r'add_argument\(\s*"(--[a-z0-9-]+)"')


def _bench_calls(scripts):
    """(script, bench, its arguments) for each benchmark that the shell scripts run, directly
    or through a wrapper function that passes "$@" on (gpu_setup.sh's `e2e 300 --seeds 1`)."""
    lines = {s: [ln.split(" #")[0] for ln in open(s).read().replace("\\\n", " ").splitlines()
                 if not ln.lstrip().startswith("#")] for s in scripts}
    wrappers = {}
    for text in lines.values():
        fn = None
        for ln in text:
            fn = m[1] if (m := re.match(r"\s*(\w+)\(\)\s*\{", ln)) else fn
            if fn and (b := BENCH.search(ln)) and '"$@"' in ln:
                wrappers[fn] = b[1]
    calls = []
    for s, text in lines.items():
        for ln in text:
            cmd = ln.split("|")[0]  # not the flags of grep or cut after it
            if b := BENCH.search(cmd):
                calls.append((os.path.basename(s), b[1], cmd[b.end():]))
            for fn, bench in wrappers.items():
                for m in re.finditer(rf"(?:^|[;&]|\s)\b{fn}\b(?!\(\))([^;&]*)", cmd):
                    calls.append((os.path.basename(s), bench, m[1]))
    return calls


def test_the_device_scripts_pass_only_flags_their_benchmarks_take():
    """A device call is scarce (minutes of a GPU budget): a script that passes a benchmark a
    flag it no longer takes must fail here on the CPU, not there."""
    takes = {os.path.basename(p)[:-3]: set(ARGUMENT.findall(open(p).read()))
             for p in glob.glob(os.path.join(ROOT, "benchmarks/bench_*.py"))}
    calls = _bench_calls(_scripts())
    assert len(calls) >= 30 and {"bench_train", "bench_env_step"} <= {b for _, b, _ in calls}
    assert any(s == "gpu_call30.sh" and b == "bench_train" for s, b, _ in calls)  # via e2e
    bad = sorted({f"{s}: {bench} {flag}" for s, bench, args in calls
                  for flag in FLAG.findall(args) if flag not in takes[bench]})
    assert not bad, "\n".join(bad)
