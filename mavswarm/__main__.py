from mavswarm.cli import main

raise SystemExit(main())
