# python -m safedrive.tune: a study file from conf/study/ (python -m safedrive.tune study=<name> picks another).
defaults:
  - study: driver
  - _self_
