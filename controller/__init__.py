"""ECU node: FOC, mu speed controllers, FDI, FTC, E2E checks, safety, replay; design toolchain."""
