from morphsym.cli.main import main

raise SystemExit(main())
