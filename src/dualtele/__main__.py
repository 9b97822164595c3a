"""`python -m dualtele ...` is the `dualtele` command."""

from dualtele.cli import main

main()
