"""The MiniWorld reference adapter (``pip install 'navi-adapter[miniworld]'``).

    python -m navi_adapter.miniworld serve --listen 127.0.0.1:50071 \\
        --episodes adapters/python/episodes/miniworld_val.json.gz
"""
