"""shapecoll's evaluation suite (issue #7): one command per table or figure.

    .venv/bin/python -m evaluation list
    .venv/bin/python -m evaluation <experiment> [--out DIR] [--quick] [experiment options]
    .venv/bin/python -m evaluation all [--quick]

Each experiment is a module of this package exposing
    DESCRIPTION: str                      one line, shown by `list`
    add_arguments(parser) -> None         its own options (optional)
    run(args, out: evaluation.report.Output) -> int
It prints its tables (markdown) on stdout and writes `<out>/<experiment>/` : the same
tables as `tables.md`, the raw numbers as `results.json`, and its plots as PNG.

Real data comes from ../shared/data beside the checkout (or $SHAPECOLL_DATA); an experiment
whose data is missing says what is missing and exits with status 3 (not a crash). This
package is not shipped in the Blender extension: it may use matplotlib, bpy (the Blender
baselines) and pyFM (`pyfmaps`), which the extension does not need.
"""
