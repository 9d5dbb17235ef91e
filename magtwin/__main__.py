from magtwin.cli import main

raise SystemExit(main())
