from lwcpl_cli.cli.app import main

main()
