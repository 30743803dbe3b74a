# gpio driver
