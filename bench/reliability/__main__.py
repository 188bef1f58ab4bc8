from bench.reliability.cli import main

raise SystemExit(main())
