#!/usr/bin/env bash
# Rerun every command whose output the documentation quotes, on the installed (locked) environment, and write
# each output onto the benchmarks page.
#
#   bash benchmarks/docs_figures.sh [quick|slow|large|all|page]    (default all; about 2 hours on 2 cores)
#
# `quick` is the walk-throughs and the small benchmarks (comparisons, the G_a study, simulation, studies, load);
# `slow` the design, objectives and solver-settings benchmarks; `large` the large-network and loss benchmarks;
# `page` reruns nothing and only writes the outputs already recorded onto the page. The first-time set-up is
# timed apart, by benchmarks/setup_benchmark.sh, since it clones and installs afresh. Each command's output goes to
# scratch/figures/<name>.txt and then into the block between `<!-- output: <name> -->` and `<!-- /output -->` of
# docs/benchmarks.md (a collapsed "Recorded output"); the guide's pictures are drawn again into docs/images/.
# The figures quoted in prose and tables are edited by hand from these outputs; tests/test_docs_figures.py checks
# the quick ones. The walk-throughs' files go to scratch/, which git ignores.
set -euo pipefail
cd "$(dirname "$0")/.."
PATH="$PWD/.venv/bin:$PATH"
export PYTHONPATH=.
# The AVX2 OpenBLAS kernels wherever the CPU has them, as the tests use (tests/conftest.py): the paper's
# ill-conditioned SDPs end at different gains with other kernels.
if grep -q ' avx2' /proc/cpuinfo 2>/dev/null; then export OPENBLAS_CORETYPE=${OPENBLAS_CORETYPE:-Haswell}; fi
# One OpenBLAS thread, as the tests use: with two, G_a's min_variance ends at other gains (ρ(S) 0.87, not 0.91).
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
OUT=scratch/figures
PAGE=docs/benchmarks.md
mkdir -p "$OUT" docs/images
NOISE='{"process": 0.01, "measurement": 0.1}'

failed=()
record() {  # record NAME COMMAND...: the command, the machine's load and the versions, then its output
    local name=$1; shift
    {
        echo "\$ $*"
        echo "# $(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg)," \
            "$(python -c 'import clarabel, cvxpy, numpy, scipy; print(f"clarabel {clarabel.__version__}, cvxpy {cvxpy.__version__}, numpy {numpy.__version__}, scipy {scipy.__version__}")')"
    } > "$OUT/$name.txt"
    if "$@" >> "$OUT/$name.txt" 2>&1; then  # a failed command is reported at the end; the others still run
        echo "$name done"
    else
        echo "$name FAILED (see $OUT/$name.txt)"
        failed+=("$name")
    fi
}

quick() {
    dse example paper --write-dir scratch > /dev/null  # the paper's cases as problem files
    record analysis dse analyze scratch/paper_gb.json
    dse design scratch/paper_gb.json -q -o scratch/gb.json
    record gb_simulation dse simulate scratch/paper_gb.json scratch/gb.json --steps 1000 --runs 100 --seed 0 \
        --noise "$NOISE" --link-loss 0.001
    record gb_comparison dse compare scratch/paper_gb.json scratch/gb.json --noise "$NOISE" \
        --steps 300 --runs 100 --seed 0 --plot docs/images/gb_comparison.png -o scratch/comparison.json
    python benchmarks/problems.py hard-ring 0 > scratch/hard_ring_0.json
    dse design scratch/hard_ring_0.json -q -o scratch/default.json
    dse design scratch/hard_ring_0.json -q --objective fastest -o scratch/fastest.json
    record hard_ring_comparison dse compare scratch/hard_ring_0.json scratch/default.json scratch/fastest.json \
        --noise "$NOISE" --steps 300 --runs 100 --seed 0 --plot docs/images/hard_ring_comparison.png \
        -o scratch/hard_ring_comparison.json
    dse plot errors scratch/paper_gb.json scratch/gb.json --steps 60 --width 800 --height 450 \
        --output docs/images/paper_gb_errors.png
    record ui_page python benchmarks/ui_page_benchmark.py
    python benchmarks/ui_screenshots.py  # docs/images/dashboard_*.png
    record ga_study dse advise scratch/paper_ga.json --changes add-edge,add-sensor --noise "$NOISE" --workers 1 \
        -o scratch/STUDY.json
    record lossy_design python benchmarks/lossy_design_benchmark.py --nodes 3,4,5,6
    record fuzz pytest tests/service/test_service_schema.py -s -q -p no:cacheprovider
    record simulation python benchmarks/simulation_benchmark.py
    record study python benchmarks/study_benchmark.py --workers 1 2
    record study_dask python benchmarks/study_dask_benchmark.py --workers 1 2
    record load_sqlite python benchmarks/load.py
    if pg_isready -q -h 127.0.0.1 -p 5432 2>/dev/null; then
        psql -q -h 127.0.0.1 -U postgres -c 'DROP DATABASE IF EXISTS dse_load' -c 'CREATE DATABASE dse_load'
        record load_postgresql python benchmarks/load.py \
            --database-url postgresql+psycopg://postgres@127.0.0.1:5432/dse_load
        psql -q -h 127.0.0.1 -U postgres -c 'DROP DATABASE dse_load'
    fi
}

slow() {
    dse example paper --write-dir scratch > /dev/null
    record design python benchmarks/design_benchmark.py
    record objectives python benchmarks/objectives_benchmark.py
    record ga_lmi dse design scratch/paper_ga.json --start lmi -o scratch/ga_lmi.json  # where Algorithm 1 fails
    record solver_settings python benchmarks/solver_settings_benchmark.py
}

large() {
    record scalable_large python benchmarks/scalable_benchmark.py --nodes 40 100 --graphs ring random \
        --full-max 400 --paths block-diagonal factor-width auto factor-width-min-variance --blas-threads 1 \
        --timeout 1500
    record scalable_fastest python benchmarks/scalable_benchmark.py --nodes 100 --graphs ring \
        --paths auto-fastest --blas-threads 1 --timeout 2400
    record scalable_pairs python benchmarks/scalable_benchmark.py --nodes 10 20 --graphs ring random \
        --seeds 0 1 2 3 --paths block-diagonal factor-width --blas-threads 1
    record scalable_hard_rings python benchmarks/scalable_benchmark.py --graphs hard-ring --seeds $(seq 0 23) \
        --paths block-diagonal factor-width
    record loss python benchmarks/loss_benchmark.py
}

page() {  # every recorded output into its block of the benchmarks page; blocks without an output are left as they are
    python - "$PAGE" "$OUT" <<'PY'
import re
import sys
from pathlib import Path

page, outputs = Path(sys.argv[1]), Path(sys.argv[2])
BLOCK = re.compile(r"<!-- output: (?P<name>[\w-]+) -->\n.*?<!-- /output -->", re.DOTALL)


def block(match: re.Match[str]) -> str:
    recorded = outputs / f"{match['name']}.txt"
    if not recorded.exists():
        return match[0]
    lines = recorded.read_text(encoding="utf-8", errors="replace").rstrip("\n").splitlines()
    body = "\n".join(f"    {line}".rstrip() for line in lines)
    return (
        f"<!-- output: {match['name']} -->\n"
        f'??? note "Recorded output: {match["name"]}"\n\n    ```text\n{body}\n    ```\n<!-- /output -->'
    )


text = page.read_text(encoding="utf-8")
names = [match["name"] for match in BLOCK.finditer(text)]
missing = sorted(path.stem for path in outputs.glob("*.txt") if path.stem not in names)
page.write_text(BLOCK.sub(block, text), encoding="utf-8")
print(f"{page}: {sum((outputs / f'{name}.txt').exists() for name in names)} of {len(names)} blocks written")
if missing:
    print(f"recorded but without a block on the page: {', '.join(missing)}", file=sys.stderr)
PY
}

case "${1:-all}" in
    quick) quick ;;
    slow) slow ;;
    large) large ;;
    all) quick; slow; large ;;
    page) ;;
    *) echo "usage: $0 [quick|slow|large|all|page]" >&2; exit 2 ;;
esac
page
if [ ${#failed[@]} -gt 0 ]; then
    echo "failed: ${failed[*]}" >&2
    exit 1
fi
