from drone.cli import main

raise SystemExit(main())
