"""``python -m hgap_mj.bench``: see `hgap_mj.bench.cli`."""

from hgap_mj.bench.cli import main

main()
