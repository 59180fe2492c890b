"""``python -m rwhe.cli``: the command line."""


from rwhe.cli import run

run()
