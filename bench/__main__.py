from .derivation import main

main()
