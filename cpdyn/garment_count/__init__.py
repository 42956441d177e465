"""The garment-count study: how single-frame and continuous accuracy on unseen garments grow with the number of
training garments of each shape, on simulated garments whose weight does not follow their shape. ``catalogue``
draws the garments, ``curve`` plans the runs over k garments a shape and fits the trend."""
