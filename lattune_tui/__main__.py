from lattune_tui.cli import main

raise SystemExit(main())
