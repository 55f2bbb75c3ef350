# buf configuration of the LocAR contract (proto/locar/v1). Lint: `npx --no-install buf lint`.
version: v2
modules:
  - path: proto
lint:
  use:
    - STANDARD
breaking:
  use:
    - FILE
