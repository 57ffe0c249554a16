# tests/fixtures holds notebooks that tests/test_make.py runs through make; nbmake must not collect them
collect_ignore_glob = ["fixtures/*"]
