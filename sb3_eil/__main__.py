from sb3_eil.cli import main

main()
